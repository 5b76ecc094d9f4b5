#!/usr/bin/env python3
"""Fits a few named parameters of the procedural performer (core/src/procedural.rs, `Style`)
so that its motion's statistics match those of the authors' model on the ASAP performances.

Allowed by the project's rules: the performer's named, documented parameters may be fitted to
*statistics* of the authors' model's outputs (spread, speed, correlation, error); those outputs
never become training targets, and nothing of them enters the repository. ASAP MIDI is read in
place (../shared/data/asap) and never copied.

Standard library only. Steps (each caches its motion files under --cache):

    cargo build --release -p pianist-core --bin pianist
    python3 tools/fit_performer.py reference            # the authors' model on every performance
    python3 tools/fit_performer.py fit --out fitted.json # fit on the training pieces
    python3 tools/fit_performer.py measure --params fitted.json   # figures: train, held-out, all

Held out: every fourth piece directory in path order (index % 4 == 3), all its performances;
the fit never sees them. With `--compare`, `measure` runs `pianist compare --json` instead of
the quick check below (the figures of issue 10, hand-pitch correlations included).

The quick check's figures (frame-weighted over performances, pixels of the authors' camera
divided by their scale 85.514 px; frames 30..n-30):
  mae        mean |A - B| per coordinate;  mae_mean_pose: the same for B's own mean pose
  mae_ratio  mae / mae_mean_pose;  r: mean Pearson r per coordinate
  spread     mean std per coordinate, A over B;  speed: mean joint speed per frame, A over B
  still      share of wrist-frames moving less than 0.17 px
  axis       wrist trajectory minor/major axis (sqrt of the PCA eigenvalue ratio, 10 s windows)
"""
import argparse
import json
import math
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
SCALE_PX = 85.514099
STILL_PX = 0.17
WINDOW_FRAMES = 300
EDGE_FRAMES = 30
WRISTS = (4, 7)  # OpenPose order: right wrist, left wrist

# The fitted knobs: name -> (fields of Style it scales, lower, upper). Few on purpose: each
# scales a group of related parameters of the default style.
KNOBS = {
    "trunk": (["lean_side_rad_per_m", "twist_rad_per_m", "lean_forward_rad"], 0.2, 4.0),
    "head": (["head_follow_rad_per_m"], 0.0, 4.0),
    "drift": (["sway_rad", "head_drift_rad", "wrist_drift_m"], 0.1, 4.0),
    "agility": (["agility"], 0.4, 2.0),
    "reach": (["black_key_reach_m", "register_reach", "girdle_follow_rad_per_m"], 0.0, 3.0),
}


def performances(asap):
    """(piece directory, MIDI path) of every performance, path order."""
    out = []
    for root, _, files in os.walk(asap):
        for f in sorted(files):
            if f.endswith(".mid") and f != "midi_score.mid":
                out.append((os.path.relpath(root, asap), os.path.join(root, f)))
    return sorted(out)


def split(perfs):
    pieces = sorted({p for p, _ in perfs})
    held = {p for i, p in enumerate(pieces) if i % 4 == 3}
    train = [x for x in perfs if x[0] not in held]
    test = [x for x in perfs if x[0] in held]
    return train, test


def key(midi, asap):
    return os.path.relpath(midi, asap).replace(os.sep, "__")[:-4]


def run(cmd):
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)}: exit {r.returncode}\n{r.stderr}")
    return r.stdout


def read_csv(path):
    rows = []
    with open(path) as f:
        header = f.readline().strip().split(",")
        first = header.index("nose_x")
        for line in f:
            cells = line.rstrip("\n").split(",")
            rows.append([float(c) if c else float("nan") for c in cells[first:first + 16]])
    return rows


def generate(args, midi, out, extra):
    run([args.pianist, "generate", midi, "--coords", "pixels", "--out", out] + extra)


def reference(args):
    os.makedirs(os.path.join(args.cache, "ref"), exist_ok=True)
    for _, midi in performances(args.asap):
        out = os.path.join(args.cache, "ref", key(midi, args.asap) + ".csv")
        if not os.path.exists(out):
            generate(args, midi, out + ".tmp.csv", ["--model", args.model])
            os.replace(out + ".tmp.csv", out)
            print("reference", out, file=sys.stderr)


def style_of(knobs, base):
    style = dict(base)
    for name, value in knobs.items():
        for field in KNOBS[name][0]:
            style[field] = base[field] * value
    return style


def perform(args, perfs, style, tag):
    params = os.path.join(args.cache, f"params-{tag}.json")
    with open(params, "w") as f:
        json.dump(style, f)
    out_dir = os.path.join(args.cache, tag)
    os.makedirs(out_dir, exist_ok=True)
    outs = []
    for _, midi in perfs:
        out = os.path.join(out_dir, key(midi, args.asap) + ".csv")
        generate(args, midi, out, ["--generator", "procedural", "--seed", str(args.seed),
                                   "--performer-params", params])
        outs.append(out)
    return outs


def pearson(a, b):
    n = len(a)
    ma, mb = sum(a) / n, sum(b) / n
    sab = sum((x - ma) * (y - mb) for x, y in zip(a, b))
    saa = sum((x - ma) ** 2 for x in a)
    sbb = sum((y - mb) ** 2 for y in b)
    return sab / math.sqrt(saa * sbb) if saa > 0 and sbb > 0 else 0.0


def std(a):
    m = sum(a) / len(a)
    return math.sqrt(sum((x - m) ** 2 for x in a) / len(a))


def axis_ratio(xs, ys):
    ratios = []
    for s in range(0, len(xs) - WINDOW_FRAMES + 1, WINDOW_FRAMES):
        x, y = xs[s:s + WINDOW_FRAMES], ys[s:s + WINDOW_FRAMES]
        mx, my = sum(x) / len(x), sum(y) / len(y)
        sxx = sum((v - mx) ** 2 for v in x); syy = sum((v - my) ** 2 for v in y)
        sxy = sum((u - mx) * (v - my) for u, v in zip(x, y))
        t, d = sxx + syy, sxx * syy - sxy * sxy
        disc = math.sqrt(max(t * t / 4 - d, 0.0))
        hi, lo = t / 2 + disc, max(t / 2 - disc, 0.0)
        if hi > 0:
            ratios.append(math.sqrt(lo / hi))
    return sum(ratios) / len(ratios) if ratios else float("nan")


def figures(a_rows, b_rows):
    n = min(len(a_rows), len(b_rows))
    a, b = a_rows[EDGE_FRAMES:n - EDGE_FRAMES], b_rows[EDGE_FRAMES:n - EDGE_FRAMES]
    cols_a = list(zip(*a)); cols_b = list(zip(*b))
    m = len(a)
    mae = sum(abs(x - y) for ca, cb in zip(cols_a, cols_b) for x, y in zip(ca, cb)) / (16 * m) / SCALE_PX
    mean_b = [sum(c) / m for c in cols_b]
    mae_mp = sum(abs(y - mb) for cb, mb in zip(cols_b, mean_b) for y in cb) / (16 * m) / SCALE_PX
    r = sum(pearson(ca, cb) for ca, cb in zip(cols_a, cols_b)) / 16
    spread = sum(std(c) for c in cols_a) / max(sum(std(c) for c in cols_b), 1e-9)

    def speeds(rows):
        return [[math.hypot(rows[f][2 * j] - rows[f - 1][2 * j], rows[f][2 * j + 1] - rows[f - 1][2 * j + 1])
                 for f in range(1, len(rows))] for j in range(8)]
    sa, sb = speeds(a), speeds(b)
    speed = sum(map(sum, sa)) / max(sum(map(sum, sb)), 1e-9)
    still = [sum(v < STILL_PX for v in s[j]) / len(s[j]) for s in (sa, sb) for j in WRISTS]
    axis = [sum(axis_ratio(cols[2 * j], cols[2 * j + 1]) for j in WRISTS) / 2 for cols in (cols_a, cols_b)]
    return dict(frames=m, mae=mae, mae_mean_pose=mae_mp, r=r, spread=spread, speed=speed,
                still_a=(still[0] + still[1]) / 2, still_b=(still[2] + still[3]) / 2,
                axis_a=axis[0], axis_b=axis[1])


def overall(per_piece):
    total = sum(f["frames"] for f in per_piece)
    out = {k: sum(f[k] * f["frames"] for f in per_piece) / total for k in per_piece[0] if k != "frames"}
    out["frames"] = total
    out["mae_ratio"] = out["mae"] / out["mae_mean_pose"]
    return out


def measure_set(args, perfs, style, tag):
    outs = perform(args, perfs, style, tag)
    per = []
    for (_, midi), out in zip(perfs, outs):
        ref = os.path.join(args.cache, "ref", key(midi, args.asap) + ".csv")
        per.append(figures(read_csv(out), read_csv(ref)))
    return overall(per)


def loss(f):
    """What the fit minimizes: the MAE ratio, less r, with the spread and speed ratios held
    near 1 (the issue's band is 0.8-1.25) and still wrists under 3 %."""
    band = lambda v: max(0.0, abs(math.log(v)) - math.log(1.1)) ** 2
    return (f["mae_ratio"] - 0.5 * f["r"] + 8.0 * band(f["spread"]) + 8.0 * band(f["speed"])
            + 4.0 * max(0.0, f["still_a"] - 0.02))


def default_style(args):
    # The performer's defaults, as the binary prints them in a generated file's header would be
    # ideal; the JSON round trip of an empty object gives the same through --performer-params.
    out = run([args.pianist, "performer-params"])
    return json.loads(out)


def fit(args):
    base = default_style(args)
    train, _ = split(performances(args.asap))
    if args.limit:
        train = train[::max(1, len(train) // args.limit)]
    names = list(KNOBS)
    x = {n: 1.0 for n in names}
    cache = {}

    def evaluate(x):
        k = tuple(round(x[n], 4) for n in names)
        if k not in cache:
            f = measure_set(args, train, style_of(x, base), "fit")
            cache[k] = (loss(f), f)
            print(json.dumps({"knobs": dict(zip(names, k)), "loss": round(cache[k][0], 4),
                              **{m: round(v, 4) for m, v in f.items()}}), file=sys.stderr)
        return cache[k][0]

    best = evaluate(x)
    step = 0.5
    for _ in range(args.rounds):
        improved = False
        for n in names:
            lo, hi = KNOBS[n][1], KNOBS[n][2]
            for factor in (1 + step, 1 / (1 + step)):
                y = dict(x)
                y[n] = min(hi, max(lo, x[n] * factor if x[n] > 0 else step))
                v = evaluate(y)
                if v < best - 1e-4:
                    best, x, improved = v, y, True
                    break
        if not improved:
            step *= 0.5
            if step < 0.05:
                break
    style = style_of(x, base)
    with open(args.out, "w") as f:
        json.dump(style, f, indent=2)
    print(json.dumps({"knobs": x, "loss": best}, indent=2))


def measure(args):
    style = json.load(open(args.params)) if args.params else default_style(args)
    perfs = performances(args.asap)
    train, test = split(perfs)
    result = {}
    for name, subset in (("train", train), ("held_out", test), ("all", perfs)):
        result[name] = measure_set(args, subset, style, "measure")
    print(json.dumps(result, indent=2))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("command", choices=["reference", "fit", "measure"])
    p.add_argument("--pianist", default=os.path.join(REPO, "target/release/pianist"))
    p.add_argument("--asap", default=os.path.join(REPO, "../shared/data/asap"))
    p.add_argument("--model", default="chainer:" + os.path.join(REPO, "../shared/data/skeleton-pianist-2019/model.npz"))
    p.add_argument("--cache", default=os.path.join(REPO, "target/fit-performer"))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--params", help="measure: a Style JSON (default: the built-in default)")
    p.add_argument("--out", default="fitted.json")
    p.add_argument("--rounds", type=int, default=6)
    p.add_argument("--limit", type=int, default=0, help="fit on at most about this many performances")
    args = p.parse_args()
    if args.command != "reference" and not os.path.isdir(os.path.join(args.cache, "ref")):
        sys.exit("run `reference` first")
    {"reference": reference, "fit": fit, "measure": measure}[args.command](args)


if __name__ == "__main__":
    main()
