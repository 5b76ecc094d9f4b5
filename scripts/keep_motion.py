"""How much of its training data's motion a network keeps (issue 10, part 3).

The training data of the default model is the procedural performer's players in turn, so the
motion to keep is their mean: for each performance, the spread (standard deviation over time
per coordinate, averaged over the 16) and the mean joint speed (px a frame) of each player,
averaged over the players. The network's are measured three ways, because the 5-frame moving
average that `pianist generate` applies to models (and never to the performer) removes quick
motion: the network smoothed against the players raw (what `pianist compare` reports), both
smoothed alike, and both raw. Frame-weighted over the performances.

    python3 scripts/keep_motion.py NET_DIR PLAYER_DIR...

The players must be the training data's: the embedded default was trained with `--hands
pitch`, so play one-track MIDI (`compose_midi ... --one-track`), where the performer splits
the hands by pitch; on the composer's two-track files it gives each track a hand, other
players than those the network learnt from.

Each folder as `pianist compare --save-a/--save-b` writes it (NAME.raw.json per performance,
pixels). Needs numpy.
"""
import glob
import json
import os
import sys

import numpy as np

HALF_WIDTH = 2  # the 5-frame centred moving average of `pianist generate`


def load(path):
    frames = json.load(open(path))["frames"]
    return np.array([f["joints"] for f in frames], float).reshape(len(frames), -1)


def smooth(x):
    """Centred moving average over the frames that exist (as core/src/smooth.rs)."""
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), 0)
    i = np.arange(len(x))
    lo, hi = np.maximum(0, i - HALF_WIDTH), np.minimum(len(x), i + HALF_WIDTH + 1)
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def correlation(a, b):
    """Mean Pearson r per coordinate: a fit to data it explains at r keeps about r of its
    spread (the spread of a conditional mean is r times the data's)."""
    n = min(len(a), len(b))
    a, b = a[:n] - a[:n].mean(0), b[:n] - b[:n].mean(0)
    return np.mean((a * b).sum(0) / np.sqrt((a * a).sum(0) * (b * b).sum(0) + 1e-12))


def spread(x):
    return x.std(0).mean()


def speed(x):
    return np.linalg.norm(np.diff(x, axis=0).reshape(len(x) - 1, -1, 2), axis=2).mean()


def main(net_dir, player_dirs):
    # Which form of the network's and of the players' motion each way compares.
    ways = {
        "network smoothed, players raw": ("smoothed", "raw"),
        "both smoothed": ("smoothed", "smoothed"),
        "both raw": ("raw", "raw"),
    }
    sums = {way: np.zeros(4) for way in ways}
    r_sum, frames = 0.0, 0
    names = sorted(glob.glob(os.path.join(net_dir, "**", "*.raw.json"), recursive=True))
    if not names:
        sys.exit(f"{net_dir}: no NAME.raw.json files")
    for path in names:
        rel = os.path.relpath(path, net_dir)
        raw = load(path)
        net = {"raw": raw, "smoothed": smooth(raw)}
        players = []
        for d in player_dirs:
            p = load(os.path.join(d, rel))[: len(raw)]
            players.append({"raw": p, "smoothed": smooth(p)})
        r_sum += len(raw) * np.mean([correlation(net["smoothed"], p["smoothed"]) for p in players])
        frames += len(raw)
        for way, (net_form, player_form) in ways.items():
            a = net[net_form]
            sums[way] += len(raw) * np.array([
                spread(a),
                speed(a),
                np.mean([spread(p[player_form]) for p in players]),
                np.mean([speed(p[player_form]) for p in players]),
            ])
    print(f"{len(names)} performances, the mean of {len(player_dirs)} players")
    for way, t in sums.items():
        print(f"{way:32s} spread {t[0] / t[2]:.2f}  speed {t[1] / t[3]:.2f}")
    print(f"{'r with the players, smoothed':32s} {r_sum / frames:.2f}")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2:])
