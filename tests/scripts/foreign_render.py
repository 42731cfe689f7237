#!/usr/bin/env python3
"""Render captures of the reference spacer with a second, independent image model,
written from ../shared/spec/reference-device.md alone (numpy ray casting, its own
lighting, texture, highlights, blur and noise), encoded with ../shared/tools/kcap.py.

usage: foreign_render.py OUT.kcap TRUTH.json [--motion bench|free] [--noise SIGMA]
                         [--defocus PX] [--exposure E] [--seed N] [--frames N]
                         [--resolution 240|480] [--loss SHARE] [--moves N]

`bench`: settings of the reference grid, two frames each under a `setting` annotation
(with `--moves N`, N frames under a `moving` annotation on the way between settings).
`free`: a knee in free motion (flexion 0 -> 110 -> 0 degrees while it rocks, slides and
lifts off), every frame under a `moving` annotation. TRUTH.json lists every frame's
seq and true pose (pitch, yaw, roll in degrees; t in mm) for the test to compare
with what `kneebench replay` writes. `--loss` loses that share of image rows on the
radio (zeroed and marked lost in the line-valid bitmap, in runs of one to three
rows, as a weak link loses them; the force rows are kept)."""
import argparse
import json
import math
import os
import sys

import numpy as np

here = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(here, "..", "..", "..", "shared", "tools"))
import kcap  # noqa: E402

# reference-device.md section 2 (camera), 3 (femoral component), 4 (force sensors)
CAMERA = {240: (96.0, 119.5), 480: (192.0, 239.5)}
K = (-0.012, 0.0025, -0.0004, 0.0)
R = 20.0
SEAT = 37.0
OFFSETS = [10240, -8192, 15360, 4096, -2048, 12288]
GAINS = [6.00e-6, 6.10e-6, 5.95e-6, 6.05e-6, 5.90e-6, 6.02e-6]
SENSOR_X = [-20, -26, -14, 20, 14, 26]
MARKERS = [(-30.0, "triangle"), (0.0, "round"), (30.0, "round"), (60.0, "square"), (90.0, "square")]


def rays(n, ss, rng):
    """Unit ray directions in C for `ss`^2 jittered samples in every pixel, and their
    field angle; pixel centres at integer coordinates, full frame."""
    f, c = CAMERA[n]
    g = (np.arange(ss) + 0.5) / ss - 0.5
    ju, jv = np.meshgrid(g, g)
    jit = rng.uniform(-0.5 / ss, 0.5 / ss, size=(2, ss * ss))
    du = ju.ravel() + jit[0]
    dv = jv.ravel() + jit[1]
    v, u = np.mgrid[0:n, 0:n].astype(np.float64)
    uu = u[..., None] + du
    vv = v[..., None] + dv
    mx, my = (uu - c) / f, (vv - c) / f
    td = np.hypot(mx, my)
    th = td.copy()
    for _ in range(12):  # Newton on theta_d(theta) = td
        t2 = th * th
        poly = th * (1 + t2 * (K[0] + t2 * (K[1] + t2 * (K[2] + t2 * K[3]))))
        dpoly = 1 + t2 * (3 * K[0] + t2 * (5 * K[1] + t2 * (7 * K[2] + t2 * 9 * K[3])))
        th = th - (poly - td) / dpoly
    s = np.where(td > 1e-12, np.sin(th) / np.maximum(td, 1e-12), 1.0)
    d = np.stack([mx * s, my * s, np.cos(th)], axis=-1)
    return d, th


def rotation(pitch, yaw, roll):
    """R_CF = R_x(pitch) R_y(roll) R_z(yaw), degrees (reference-device.md section 1)."""
    a, b, c = map(math.radians, (pitch, roll, yaw))
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rx @ ry @ rz


def in_marker(x, arc):
    """Whether surface points (x along the axis, arc angle in degrees) lie on a printed
    marker: sizes along the surface, centred on the control points (a triangle's
    centroid), apex towards increasing arc angle."""
    hit = np.zeros(x.shape, bool)
    for side in (-12.0, 12.0):
        dx = x - side
        for alpha, kind in MARKERS:
            s = R * np.radians(arc - alpha)
            if kind == "round":
                hit |= dx * dx + s * s <= 2.5 ** 2
            elif kind == "square":
                hit |= (np.abs(dx) <= 2.5) & (np.abs(s) <= 2.5)
            else:
                h = 6.0 * math.sqrt(3.0) / 2.0
                hit |= (s >= -h / 3) & (np.abs(dx) <= (2 * h / 3 - s) / math.sqrt(3.0))
    return hit


def render(d, th, pose, look, rng):
    pitch, yaw, roll, t = pose
    rcf = rotation(pitch, yaw, roll)
    o = -rcf @ np.asarray(t)  # the camera centre in F
    df = d @ rcf.T  # ray directions in F
    b = o[1] * df[..., 1] + o[2] * df[..., 2]
    a = df[..., 1] ** 2 + df[..., 2] ** 2
    cc = o[1] ** 2 + o[2] ** 2 - R * R
    disc = b * b - a * cc
    hit = disc > 0
    s = np.where(hit, (-b - np.sqrt(np.maximum(disc, 0))) / np.maximum(a, 1e-12), np.inf)
    hit &= s > 0
    p = o + s[..., None] * df
    x = p[..., 0]
    on_metal = hit & (np.abs(x) >= 6.0) & (np.abs(x) <= 32.0)
    notch = hit & (np.abs(x) < 6.0)
    arc = np.degrees(np.arctan2(p[..., 1], -p[..., 2]))
    marker = on_metal & in_marker(x, arc)
    # Lambert under the LEDs beside the lens (a light at the camera centre), falling
    # with the square of the distance; a Blinn highlight where the normal faces back
    nf = np.stack([np.zeros_like(x), p[..., 1] / R, p[..., 2] / R], axis=-1)
    cos_i = np.clip(-(nf * df).sum(-1), 0.0, 1.0)
    dist = np.where(hit, s, 1.0)
    light = cos_i * (17.0 / dist) ** 2
    albedo = np.where(marker, look["marker"], look["metal"])
    i = look["exposure"] * albedo * light
    i = i + np.where(on_metal & ~marker, look["highlight"] * cos_i ** look["shininess"], 0.0)
    # low-frequency unevenness of the diffusing shell, and vignetting
    v, u = np.mgrid[0:d.shape[0], 0:d.shape[1]] / d.shape[0]
    uneven = 1.0 + look["uneven"] * np.sin(5.1 * u + 1.3) * np.cos(3.7 * v - 0.4)
    i = i * uneven[..., None] * (1.0 - 0.5 * (th / math.radians(70.0)) ** 2)
    i = np.where(on_metal, i, np.where(notch, 0.02, 0.04))
    i = np.where(th > math.radians(72.0), 0.0, i)
    img = i.mean(-1)
    if look["defocus"] > 0:
        img = blur(img, look["defocus"])
    img = img + rng.normal(0.0, look["noise"] / 255.0, img.shape)
    return np.clip(img, 0.0, 1.0)


def blur(img, sigma):
    """A Gaussian defocus of `sigma` px, separable, edges extended."""
    r = int(math.ceil(4 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    for axis in (0, 1):
        pad = [(r, r) if a == axis else (0, 0) for a in (0, 1)]
        e = np.pad(img, pad, mode="edge")
        img = sum(w * np.take(e, np.arange(j, j + img.shape[axis]), axis=axis)
                  for j, w in enumerate(k))
    return img


def pack(img):
    g8 = np.round(img * 255.0).astype(np.uint8)
    return kcap.rgb565_pack(np.stack([g8, g8, g8], axis=-1))


def forces(pose, total=70.0):
    """Six sensor loads: the compartments' share follows the roll."""
    share = 0.5 + 0.04 * pose[2]
    med, lat = total * share, total * (1 - share)
    return [med / 3] * 3 + [lat / 3] * 3


def bench_poses(frames, moves=0):
    settings = []
    k = 0
    for p in range(0, 91, 10):
        for y in range(-15, 16, 5):
            for t in range(-15, 16, 5):
                if k % 37 == 11:
                    settings.append((float(p), float(y), float(t)))
                k += 1
    out = []
    last = None
    for p, y, t in settings[: max(1, frames // 2)]:
        if last is not None:
            # the platform moving from the last setting, `moves` frames on the way
            for j in range(1, moves + 1):
                u = j / (moves + 1)
                pp, yy, tt = (a + u * (b - a) for a, b in zip(last, (p, y, t)))
                out.append(((pp, yy, 0.0, (tt, 0.0, SEAT)), {"kind": "moving",
                            "label": "platform moving"}))
        last = (p, y, t)
        for _ in range(2):
            out.append(((p, y, 0.0, (t, 0.0, SEAT)), {"kind": "setting", "pitch_deg": p,
                        "yaw_deg": y, "tx_mm": t, "label": f"p{p:g} y{y:g} t{t:g}"}))
    return out


def free_poses(frames, rng):
    out = []
    ph = rng.uniform(0, 2 * math.pi, 4)
    for k in range(frames):
        u = k / max(1, frames - 1)
        flex = 110.0 * math.sin(math.pi * u) ** 2
        roll = 3.5 * math.sin(2 * math.pi * 1.5 * u + ph[0])
        yaw = 8.0 * math.sin(2 * math.pi * 0.8 * u + ph[1])
        ty = 2.0 * math.sin(2 * math.pi * 1.1 * u + ph[2])
        tx = 3.0 * math.sin(2 * math.pi * 0.6 * u + ph[3])
        lift = 1.5 * max(0.0, math.sin(2 * math.pi * 2.0 * u)) ** 2
        out.append(((flex, yaw, roll, (tx, ty, SEAT + lift)), None))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("truth")
    ap.add_argument("--motion", choices=["bench", "free"], default="free")
    ap.add_argument("--noise", type=float, default=4.0)
    ap.add_argument("--defocus", type=float, default=0.7)
    ap.add_argument("--exposure", type=float, default=0.75)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--resolution", type=int, choices=[240, 480], default=240)
    ap.add_argument("--loss", type=float, default=0.0)
    ap.add_argument("--moves", type=int, default=0,
                    help="bench: frames taken while the platform moves between settings")
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    look = {"metal": 0.6, "marker": 0.11, "exposure": a.exposure, "highlight": 0.18,
            "shininess": 40.0, "uneven": 0.1, "defocus": a.defocus, "noise": a.noise}
    n = a.resolution
    d, th = rays(n, 4, rng)
    poses = bench_poses(a.frames, a.moves) if a.motion == "bench" else free_poses(a.frames, rng)
    s = bytearray(kcap.encode_info("KBRX-FOREIGN-R", (1, 2, 0), 0x5EED))
    if a.motion == "free":
        s += kcap.encode_annotation({"kind": "moving", "label": "free motion"})
    truth = []
    sample_seq = 0
    last = None
    for seq, (pose, note) in enumerate(poses):
        if note is not None and note != last:
            s += kcap.encode_annotation(note)
            last = note
        img = render(d, th, pose, look, rng)
        px = bytearray(pack(img))
        loads = forces(pose)
        samples = [(sample_seq + j, [int(round(OFFSETS[c] + loads[c] / GAINS[c])) for c in range(6)])
                   for j in range(4)]
        sample_seq += 4
        blk = kcap.encode_force_block(samples, n)
        px[: len(blk)] = blk
        valid = [True] * n
        row = 4
        while a.loss > 0 and row < n:
            if rng.random() < a.loss / 2.0:
                for r in range(row, min(n, row + int(rng.integers(1, 4)))):
                    valid[r] = False
                    px[r * n * 2:(r + 1) * n * 2] = bytes(n * 2)
                row += 4
            row += 1
        lost = valid.count(False)
        rexp = (n * n * 2 + 239) // 240
        s += kcap.encode_frame(seq, 1_000_000 + seq * 125_000, n, bytes(px), line_valid=valid,
                               radio_received=rexp - (lost * n * 2 + 239) // 240)
        pitch, yaw, roll, t = pose
        truth.append({"seq": seq, "pitch_deg": pitch, "yaw_deg": yaw, "roll_deg": roll,
                      "t_mm": list(t)})
    with open(a.out, "wb") as fh:
        fh.write(s)
    with open(a.truth, "w") as fh:
        json.dump({"frames": truth}, fh)


if __name__ == "__main__":
    main()
