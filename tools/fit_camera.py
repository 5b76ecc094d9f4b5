#!/usr/bin/env python3
"""Derives the paper's camera and the seated body's neutral pose (core/src/body/camera.rs,
core/src/body/mod.rs constants) from the authors' mean pose.

The authors' model draws 2-D points on one camera's 720x480 image. This script places a
plausible seated adult (metres, the world frame of core/src/body) before a real 88-key
keyboard and fits a pinhole camera (position, yaw, pitch, roll, focal length; principal point
at the image centre) and a few body measures, held near anatomical priors, so that the
projected neutral pose lands on the authors' mean pose (REFERENCE_MEAN_POSE_PX of
core/src/procedural.rs, the mean of their model's outputs on their four example pieces).

Standard library only:  python3 tools/fit_camera.py
"""
import math

MEAN_POSE_PX = [
    (318.75, 131.10), (384.28, 195.48), (327.28, 192.20), (298.08, 300.40),
    (242.00, 354.20), (440.18, 196.43), (432.28, 358.00), (313.38, 390.03),
]
WHITE_KEY_M = 0.0235
NEUTRAL_PITCH = (58.0, 71.7)  # left, right: mean pitch of each hand's notes (procedural.rs)


def white_index(pitch):
    octave, pc = divmod(pitch, 12)
    return octave * 7 + [0, 0, 1, 1, 2, 3, 3, 4, 4, 5, 5, 6][pc]


def key_x(pitch):
    """Centre of a key, x in metres, middle C at 0 (black keys on the white keys' boundary)."""
    p = int(math.floor(pitch))
    frac = pitch - p
    def centre(q):
        black = (q % 12) in (1, 3, 6, 8, 10)
        w = white_index(q) - white_index(60)
        return (w + 0.5) * WHITE_KEY_M if black else w * WHITE_KEY_M
    return centre(p) + frac * (centre(p + 1) - centre(p))


def sub(a, b): return [a[i] - b[i] for i in range(3)]
def add(a, b): return [a[i] + b[i] for i in range(3)]
def mul(a, k): return [x * k for x in a]
def dot(a, b): return sum(a[i] * b[i] for i in range(3))
def cross(a, b): return [a[1]*b[2]-a[2]*b[1], a[2]*b[0]-a[0]*b[2], a[0]*b[1]-a[1]*b[0]]
def norm(a):
    n = math.sqrt(dot(a, a)); return mul(a, 1.0 / n)


def ik(shoulder, wrist, upper, fore, pole):
    """Two-bone IK: the elbow in the plane of shoulder, wrist and the pole direction."""
    to = sub(wrist, shoulder); d = math.sqrt(dot(to, to)); u = mul(to, 1 / d)
    d = min(d, (upper + fore) * 0.999)
    a = (upper*upper + d*d - fore*fore) / (2*upper*d)
    a = max(-1, min(1, a)); s = math.sqrt(1 - a*a)
    p = sub(pole, mul(u, dot(pole, u))); p = norm(p)
    return add(shoulder, add(mul(u, upper * a), mul(p, upper * s)))


def camera_basis(yaw, pitch, roll):
    f = [math.cos(pitch) * math.sin(yaw), math.sin(pitch), math.cos(pitch) * math.cos(yaw)]
    r = norm(cross(f, [0, 1, 0])); u = cross(r, f)
    cr, sr = math.cos(roll), math.sin(roll)
    r, u = add(mul(r, cr), mul(u, sr)), add(mul(u, cr), mul(r, -sr))
    return f, r, u


def project(p, cam):
    pos, (f, r, u), focal = cam
    d = sub(p, pos); z = dot(d, f)
    return (360.0 + focal * dot(d, r) / z, 240.0 - focal * dot(d, u) / z)


PRIOR = dict(  # name: (value, tolerance) metres
    neck_x=(0.03, 0.05), neck_y=(1.12, 0.06), neck_z=(0.40, 0.08), half_width=(0.18, 0.03),
    shoulder_drop=(0.02, 0.02), nose_up=(0.17, 0.04), nose_fwd=(0.10, 0.04),
    wrist_y=(0.78, 0.03), wrist_z=(-0.02, 0.04), pole_x=(1.0, 0.5), pole_z=(0.6, 0.5),
)
UPPER_M, FORE_M = 0.29, 0.26


def body(b):
    neck = [b['neck_x'], b['neck_y'], b['neck_z']]
    nose = add(neck, [0, b['nose_up'], -b['nose_fwd']])
    rs = add(neck, [b['half_width'], -b['shoulder_drop'], 0])
    ls = add(neck, [-b['half_width'], -b['shoulder_drop'], 0])
    rw = [key_x(NEUTRAL_PITCH[1]), b['wrist_y'], b['wrist_z']]
    lw = [key_x(NEUTRAL_PITCH[0]), b['wrist_y'], b['wrist_z']]
    re = ik(rs, rw, UPPER_M, FORE_M, [b['pole_x'], -0.5, b['pole_z']])
    le = ik(ls, lw, UPPER_M, FORE_M, [-b['pole_x'], -0.5, b['pole_z']])
    return [nose, neck, rs, re, rw, ls, le, lw]


NAMES = list(PRIOR) + ['cx', 'cy', 'cz', 'yaw', 'pitch', 'roll', 'focal']
START = [PRIOR[k][0] for k in PRIOR] + [-1.2, 1.3, -1.2, math.radians(35), math.radians(-10), 0.0, 700.0]


def unpack(v):
    b = dict(zip(PRIOR, v[:len(PRIOR)]))
    cx, cy, cz, yaw, pitch, roll, focal = v[len(PRIOR):]
    return b, ([cx, cy, cz], camera_basis(yaw, pitch, roll), focal)


def cost(v):
    b, cam = unpack(v)
    err = 0.0
    for p, (x, y) in zip(body(b), MEAN_POSE_PX):
        try:
            u, w = project(p, cam)
        except ZeroDivisionError:
            return 1e12
        err += (u - x) ** 2 + (w - y) ** 2
    for k, (m, tol) in PRIOR.items():
        err += 25.0 * ((b[k] - m) / tol) ** 2  # 5 px of error per tolerance
    return err


def nelder_mead(f, x0, steps, iters):
    n = len(x0)
    pts = [x0] + [[x0[j] + (steps[j] if j == i else 0) for j in range(n)] for i in range(n)]
    vals = [f(p) for p in pts]
    for _ in range(iters):
        order = sorted(range(n + 1), key=lambda i: vals[i])
        pts = [pts[i] for i in order]; vals = [vals[i] for i in order]
        c = [sum(p[j] for p in pts[:-1]) / n for j in range(n)]
        xr = [c[j] + (c[j] - pts[-1][j]) for j in range(n)]; fr = f(xr)
        if fr < vals[0]:
            xe = [c[j] + 2 * (c[j] - pts[-1][j]) for j in range(n)]; fe = f(xe)
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = [c[j] + 0.5 * (pts[-1][j] - c[j]) for j in range(n)]; fc = f(xc)
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:
                pts = [pts[0]] + [[pts[0][j] + 0.5 * (p[j] - pts[0][j]) for j in range(n)] for p in pts[1:]]
                vals = [vals[0]] + [f(p) for p in pts[1:]]
    i = min(range(n + 1), key=lambda i: vals[i])
    return pts[i], vals[i]


if __name__ == '__main__':
    steps = [0.02] * len(PRIOR) + [0.2, 0.2, 0.2, 0.1, 0.1, 0.05, 50.0]
    best, val = START, cost(START)
    for restart in range(12):
        best, val = nelder_mead(cost, best, steps, 4000)
        steps = [s * 0.7 for s in steps]
    b, cam = unpack(best)
    print(f"cost {val:.1f}")
    for k in NAMES:
        print(f"  {k} = {dict(zip(NAMES, best))[k]:.5f}")
    names = ['nose', 'neck', 'r_sh', 'r_el', 'r_wr', 'l_sh', 'l_el', 'l_wr']
    for n, p, (x, y) in zip(names, body(b), MEAN_POSE_PX):
        u, w = project(p, cam)
        print(f"  {n:5} world ({p[0]:+.4f} {p[1]:+.4f} {p[2]:+.4f}) -> ({u:6.1f} {w:6.1f}) mean ({x:6.1f} {y:6.1f}) err {math.hypot(u-x, w-y):4.1f} px")
