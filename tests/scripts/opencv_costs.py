#!/usr/bin/env python3
"""What OpenCV's equivalents of kneebench's per-frame tracking stages cost here.

Times each stand-in single-threaded (cv2.setNumThreads(1)) at 240x240 and 480x480 and
prints a Markdown table of medians.  The fisheye is 140 deg: f = width/2.44 px, centred,
small k1..k3.  The edge row filters the whole frame, where the tracker searches 1-D
edges along ~500 contour normals; the undistortion map is built once, untimed.

Frames come from `kneebench sim --plan kinetic-good --resolution N` (the release binary)
read with the independent reader ../shared/tools/kcap.py: the middle frame with no lost
rows, RGB565 to grayscale, force rows 0-3 zeroed.  With --capture PATH one frame of that
capture is used, resized to each size.  Calls run round-robin (every stage and size in
turn, like one frame's pipeline), so load changes on the machine spread over all rows
alike; each row is the median of --reps calls.

    python3 tests/scripts/opencv_costs.py [--reps 300] [--capture PATH]

Needs `pip install opencv-python-headless numpy`; exits 2 without them.
"""
import argparse, os, platform, statistics, subprocess, sys, tempfile, time

try:
    import cv2
    import numpy as np
except ImportError as e:
    print(f"opencv_costs.py: needs cv2 and numpy ({e}); pip install opencv-python-headless numpy",
          file=sys.stderr)
    sys.exit(2)

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
KCAP_DIR = os.path.join(ROOT, "..", "shared", "tools")
SIZES = (240, 480)


def read_frame(path):
    sys.path.insert(0, KCAP_DIR)
    import kcap
    frames = [o for kind, o, _ in kcap.read_capture(path) if kind == "frame"]
    if not frames:
        sys.exit(f"opencv_costs.py: no FRAME packets in {path}")
    whole = [f for f in frames if all(f.line_valid)] or frames
    f = whole[len(whole) // 2]
    g = cv2.cvtColor(kcap.rgb565_unpack(f.pixels, f.width, f.height), cv2.COLOR_RGB2GRAY)
    g[:4] = 0  # force samples, not image
    return g


def frames(args):
    if args.capture:
        g = read_frame(args.capture)
        interp = lambda n: cv2.INTER_AREA if g.shape[0] > n else cv2.INTER_LINEAR
        return f"{args.capture} ({g.shape[1]}x{g.shape[0]}, resized)", {
            n: g if g.shape == (n, n) else cv2.resize(g, (n, n), interpolation=interp(n)) for n in SIZES}
    if not os.access(args.kneebench, os.X_OK):
        sys.exit(f"opencv_costs.py: no {args.kneebench}; run `cargo build --release` or pass --capture")
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for n in SIZES:
            p = os.path.join(d, f"{n}.kcap")
            cmd = [args.kneebench, "sim", "--plan", "kinetic-good", "--resolution", str(n), "--out", p]
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            out[n] = read_frame(p)
    return "kneebench sim --plan kinetic-good", out


def medians_us(fns, reps):
    [fn() for fn in fns for _ in range(5)]  # warm-up
    t = [[] for _ in fns]
    for _ in range(reps):
        for fn, ts in zip(fns, t):
            t0 = time.perf_counter_ns()
            fn()
            ts.append(time.perf_counter_ns() - t0)
    return [statistics.median(ts) / 1e3 for ts in t]


def stages(g, rng):
    """-> ([(stage, OpenCV call, zero-argument function)], contours matched in stage 4)."""
    n = g.shape[0]
    K = np.array([[n / 2.44, 0, n / 2], [0, n / 2.44, n / 2], [0, 0, 1]])
    D = np.array([[-0.02], [0.005], [-0.001], [0.0]])
    rvec, tvec = np.array([[0.15], [-0.1], [0.05]]), np.array([[1.0], [-2.0], [30.0]])
    ang = rng.uniform(0, 2 * np.pi, 600)
    pts = np.stack([12 * np.cos(ang), 8 * np.sin(ang), rng.uniform(-3, 3, 600)], 1).reshape(1, -1, 3)
    planar = np.array([[x, y, 0.0] for x in (-8, -4, 0, 4, 8) for y in (-6, 6)]).reshape(1, -1, 3)
    img_pts = cv2.fisheye.projectPoints(planar, rvec, tvec, K, D)[0] + rng.normal(0, 0.3, (1, 10, 2))
    und = cv2.fisheye.undistortPoints(img_pts, K, D, P=K)
    r0, t0 = cv2.solvePnP(planar, und, K, None, flags=cv2.SOLVEPNP_IPPE)[1:]
    Kn = cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(K, D, (n, n), np.eye(3), balance=0.0)
    m1, m2 = cv2.fisheye.initUndistortRectifyMap(K, D, np.eye(3), Kn, (n, n), cv2.CV_16SC2)
    ms = [np.zeros((100, 100), np.uint8) for _ in range(3)]  # templates: disc, square, triangle
    cv2.circle(ms[0], (50, 50), 30, 255, -1)
    cv2.rectangle(ms[1], (20, 20), (80, 80), 255, -1)
    cv2.fillPoly(ms[2], [np.array([[50, 15], [85, 80], [15, 80]], np.int32)], 255)
    tmpl = [cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[0][0] for m in ms]

    def contours_match():
        b = cv2.adaptiveThreshold(cv2.GaussianBlur(g, (5, 5), 0), 255, cv2.ADAPTIVE_THRESH_MEAN_C,
                                  cv2.THRESH_BINARY_INV, n // 8 | 1, 10)
        cs, _ = cv2.findContours(b, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        return [min(cv2.matchShapes(c, t, cv2.CONTOURS_MATCH_I1, 0) for t in tmpl) for c in cs]

    # ECC: the 64x64 patch with the most gradient against the frame turned 1 deg and moved 1.4 px
    gf = g.astype(np.float32)
    grad = cv2.blur(cv2.magnitude(cv2.Sobel(gf, cv2.CV_32F, 1, 0), cv2.Sobel(gf, cv2.CV_32F, 0, 1)), (31, 31))
    cy, cx = np.add(np.unravel_index(np.argmax(grad[40:n - 40, 40:n - 40]), (n - 80, n - 80)), 40)
    moved = cv2.warpAffine(gf, cv2.getRotationMatrix2D((float(cx), float(cy)), 1.0, 1.0)
                           + [[0, 0, 1.2], [0, 0, -0.8]], (n, n))
    win = np.s_[cy - 32:cy + 32, cx - 32:cx + 32]
    crit = (cv2.TERM_CRITERIA_COUNT, 20, 0)  # exactly 20 iterations
    ecc = lambda: cv2.findTransformECC(gf[win], moved[win], np.eye(2, 3, dtype=np.float32),
                                       cv2.MOTION_EUCLIDEAN, crit, None, 5)
    fe, pnp, it = cv2.fisheye, cv2.solvePnP, cv2.SOLVEPNP_ITERATIVE
    return [
        ("1 edges", "GaussianBlur 5x5 + Canny(20, 60)", lambda: cv2.Canny(cv2.GaussianBlur(g, (5, 5), 1.2), 20, 60)),
        ("2 projection", "fisheye.projectPoints, 600 pts + jacobian", lambda: fe.projectPoints(pts, rvec, tvec, K, D)),
        ("3a undistort pts", "fisheye.undistortPoints, 10 pts", lambda: fe.undistortPoints(img_pts, K, D, P=K)),
        ("3b pose", "solvePnP ITERATIVE, 10 pts, cold", lambda: pnp(planar, und, K, None, flags=it)),
        ("3c pose", "solvePnP ITERATIVE, 10 pts, warm start",
         lambda: pnp(planar, und, K, None, r0.copy(), t0.copy(), True, it)),
        ("3d pose", "solvePnP IPPE, 10 pts", lambda: pnp(planar, und, K, None, flags=cv2.SOLVEPNP_IPPE)),
        ("4 markers", "blur + adaptiveThreshold + findContours + matchShapes x3", contours_match),
        ("5 undistort img", "remap INTER_LINEAR, CV_16SC2 fisheye map", lambda: cv2.remap(g, m1, m2, cv2.INTER_LINEAR)),
        ("6 refinement", "findTransformECC EUCLIDEAN, 20 it, 64x64", ecc),
    ], len(contours_match())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--capture", help="a .kcap to take the frame from (default: run the simulator)")
    ap.add_argument("--kneebench", default=os.path.join(ROOT, "target", "release", "kneebench"))
    ap.add_argument("--reps", type=int, default=300, help="timed calls per stage and size")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    src, imgs = frames(args)
    rows = {n: stages(imgs[n], np.random.default_rng(1)) for n in SIZES}
    keys = [(n, k) for n in SIZES for k in range(len(rows[n][0]))]
    us = dict(zip(keys, medians_us([rows[n][0][k][2] for n, k in keys], args.reps)))
    cpu = platform.processor() or platform.machine()
    if os.path.exists("/proc/cpuinfo"):
        names = [l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")]
        cpu = names[0] if names else cpu
    print(f"OpenCV {cv2.__version__}, numpy {np.__version__}, cv2.getNumThreads() = {cv2.getNumThreads()}, "
          f"{cpu} x{os.cpu_count()}, load {os.getloadavg()[0]:.1f}; frames: {src}; "
          f"median of {args.reps} calls\n")
    print("| stage | OpenCV call | 240² median | 480² median |\n| --- | --- | ---: | ---: |")
    for k, (stage, call, _) in enumerate(rows[240][0]):
        print(f"| {stage} | {call} | {us[240, k]:.1f} µs | {us[480, k]:.1f} µs |")
    print(f"\nStage 4 matches {rows[240][1]} contours at 240² and {rows[480][1]} at 480².")


if __name__ == "__main__":
    main()
