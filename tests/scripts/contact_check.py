#!/usr/bin/env python3
"""Recompute the contact map of contact.md §2 independently (standard library only) and
compare it cell for cell with kneebench's.

usage: contact_check.py MAPS_FILE     exit 0 when every cell agrees

MAPS_FILE holds, per pose, one line `pose pitch_deg yaw_deg roll_deg tx ty tz` followed
by two lines `medial g0 g1 …` and `lateral g0 g1 …`: the gaps in mm of the 13,440 cells
in the spec's order (j-major: cell (i, j) at position 120 j + i), `inf` where there is
no gap. The reference insert and component are this script's own constants, from the
spec, not from kneebench."""
import math
import sys

R_S, R_C, HEIGHT, CROWN_X = 40.0, 60.0, 17.0, 19.0
RADIUS, INNER, OUTER = 20.0, 6.0, 32.0
CONTACT = 0.5


def z_insert(x, y):
    return HEIGHT + (R_S - math.sqrt(R_S * R_S - y * y)) - (R_C - math.sqrt(R_C * R_C - (abs(x) - CROWN_X) ** 2))


def rotation(pitch, yaw, roll):
    """R_CF = R_x(θ) R_y(φ) R_z(ψ), reference-device.md §1."""
    t, f, s = (math.radians(a) for a in (pitch, roll, yaw))
    rx = [[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]]
    ry = [[math.cos(f), 0, math.sin(f)], [0, 1, 0], [-math.sin(f), 0, math.cos(f)]]
    rz = [[math.cos(s), -math.sin(s), 0], [math.sin(s), math.cos(s), 0], [0, 0, 1]]

    def mul(a, b):
        return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]

    return mul(mul(rx, ry), rz)


def gap(r, t, x, y):
    """The femoral surface's first meeting with the vertical line through (x, y),
    found geometrically in F: the line projected on the plane across the cylinder's
    axis passes the axis at a distance h; it meets the circle √(R² − h²) before and
    after its closest approach."""
    zi = z_insert(x, y)
    d = [x - t[0], y - t[1], zi - t[2]]
    p = [sum(r[i][k] * d[k] for k in range(3)) for i in range(3)]  # the insert point in F
    u = [r[i][2] for i in range(3)]  # +Z_C in F
    speed = math.hypot(u[1], u[2])  # how fast the line crosses the (y, z) plane
    if speed < 1e-9:
        return math.inf
    e = (u[1] / speed, u[2] / speed)
    along = p[1] * e[0] + p[2] * e[1]  # the insert point's place along the projected line
    h2 = p[1] ** 2 + p[2] ** 2 - along ** 2
    if h2 > RADIUS ** 2:
        return math.inf
    # first meeting: √(R² − h²) before the closest approach, which lies −along ahead
    s = (-along - math.sqrt(RADIUS ** 2 - h2)) / speed
    xf = abs(p[0] + s * u[0])
    if not (INNER <= xf <= OUTER):
        return math.inf
    return s


def main():
    lines = open(sys.argv[1]).read().split("\n")
    bad, cells, poses = [], 0, 0
    k = 0
    while k < len(lines):
        if not lines[k].startswith("pose"):
            k += 1
            continue
        pitch, yaw, roll, tx, ty, tz = (float(v) for v in lines[k].split()[1:7])
        r = rotation(pitch, yaw, roll)
        poses += 1
        for side, sign in (("medial", -1.0), ("lateral", 1.0)):
            k += 1
            words = lines[k].split()
            assert words[0] == side, words[0]
            got = [float(v) for v in words[1:]]
            assert len(got) == 120 * 112, len(got)
            for j in range(112):
                y = -13.875 + 0.25 * j
                for i in range(120):
                    x = sign * (4.125 + 0.25 * i)
                    want = gap(r, (tx, ty, tz), x, y)
                    g = got[120 * j + i]
                    cells += 1
                    if math.isinf(want) or math.isinf(g):
                        ok = math.isinf(want) and math.isinf(g)
                    else:
                        # the gaps to 1e-6 mm; contact the same unless on the threshold
                        ok = abs(want - g) < 1e-6 and ((want <= CONTACT) == (g <= CONTACT) or abs(want - CONTACT) < 1e-6)
                    if not ok and len(bad) < 10:
                        bad.append(f"pose {poses} {side} cell ({i}, {j}): kneebench {g} vs {want}")
                    elif not ok:
                        bad.append("")
        k += 1
    if bad:
        print(f"{len(bad)} cells disagree")
        print("\n".join(b for b in bad if b))
        sys.exit(1)
    print(f"contact maps agree cell for cell: {poses} poses, {cells} cells")


main()
