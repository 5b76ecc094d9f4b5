"""Runs the authors' published network in float64 (and float32) with PyTorch, straight from the
README's description in ../shared/data/skeleton-pianist-2019, and compares with their
`raw_eval.npy` and, optionally, with our raw CSV output.

With --per-window, BatchNorm uses each window's own statistics (what their script computes)
and the comparison is with `raw_train.npy`. It shows how far an implementation that ignores
Chainer's float32 order lands: 3.4e-4 in song_wo_words' silent opening (eval), 1.07e-3 on
Beethoven and 3.7e-3 on song_wo_words per window, in float64 as in float32. That is why
`core/src/chainer_forward.rs` follows Chainer's order (`chainer3_forward.py` reproduces the
reference bit for bit).

    python tests/reference/float64_forward.py song_wo_words [--frames 600] [--ours raw.csv]

`raw.csv` from: pianist generate X.mid --model chainer:model.npz --compat-2019 \
    --coords normalized --no-smooth --out raw.csv
Needs numpy and torch (CPU). A manual check, not run by `cargo test`.
"""
import argparse
import csv

import numpy as np
import torch
import torch.nn.functional as F

DATA = "../shared/data/skeleton-pianist-2019"


def forward(model, windows, dtype, per_window=False):
    t = lambda key: torch.tensor(model[key], dtype=dtype)

    def batch_norm(x, p):
        shape = (1, -1, 1, 1)
        if per_window:  # Chainer's train mode, one window per call: the window's own statistics
            mean = x.mean(dim=(2, 3), keepdim=True)
            var = ((x - mean) ** 2).mean(dim=(2, 3), keepdim=True)
        else:
            mean, var = t(p + "/avg_mean").reshape(shape), t(p + "/avg_var").reshape(shape)
        gamma, beta = t(p + "/gamma").reshape(shape), t(p + "/beta").reshape(shape)
        return (x - mean) / torch.sqrt(var + 2e-5) * gamma + beta

    def lstm(xs, p):
        w, b, lateral = t(p + "/upward/W"), t(p + "/upward/b"), t(p + "/lateral/W")
        units = lateral.shape[1]
        h = torch.zeros(units, dtype=dtype)
        c = torch.zeros(units, dtype=dtype)
        out = []
        for x in xs:
            z = (w @ x + b + lateral @ h).reshape(units, 4)  # gates interleaved per unit
            a, i, f, o = torch.tanh(z[:, 0]), *(torch.sigmoid(z[:, g]) for g in (1, 2, 3))
            c = a * i + f * c
            h = o * torch.tanh(c)
            out.append(h)
        return torch.stack(out)

    x = torch.tensor(windows[:, None], dtype=dtype)
    x = F.conv2d(x, t("conv_1/W"), t("conv_1/b"))
    x = F.max_pool2d(F.leaky_relu(batch_norm(x, "bn_1"), 0.2), (3, 2), (3, 2), ceil_mode=True)
    x = F.conv2d(x, t("conv_2/W"), t("conv_2/b"))
    x = F.max_pool2d(F.leaky_relu(batch_norm(x, "bn_2"), 0.2), 2, 2, ceil_mode=True)
    x = F.leaky_relu(x.reshape(len(windows), -1) @ t("linear_1/W").T + t("linear_1/b"), 0.2)
    y = lstm(lstm(x, "lstm_1"), "lstm_2")
    return (y @ t("fc_out/W").T + t("fc_out/b")).numpy().astype(np.float64)


def report(label, a, b, silent):
    diff = np.abs(a - b).max(axis=1)
    # Rows whose window is silent, or was silent within the last 5 s (the LSTM carries it).
    settled = np.convolve(silent.astype(float), np.ones(150), mode="full")[: len(silent)] == 0
    print(
        f"{label}: max {diff.max():.2e} (frame {diff.argmax() + 30}); "
        f"away from silent windows {diff[settled].max() if settled.any() else 0:.2e}; "
        f"rows over 1e-4: {(diff > 1e-4).sum()}"
    )


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("piece")
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--ours")
    parser.add_argument(
        "--per-window", action="store_true", help="BatchNorm on each window's statistics, vs raw_train.npy"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    model = np.load(f"{DATA}/model.npz")
    roll = np.load(f"{DATA}/reference/{args.piece}/pianoroll.npy").astype(np.float64)
    target = "raw_train" if args.per_window else "raw_eval"
    reference = np.load(f"{DATA}/reference/{args.piece}/{target}.npy").astype(np.float64)
    count = min(roll.shape[1] - 60, args.frames)
    windows = np.stack([roll[:, k : k + 60] for k in range(count)])
    silent = windows.sum(axis=(1, 2)) == 0
    reference = reference[:count]
    f64 = forward(model, windows, torch.float64, args.per_window)
    report("float64 vs reference", f64, reference, silent)
    f32 = forward(model, windows, torch.float32, args.per_window)
    report("float32 vs reference", f32, reference, silent)
    if args.ours:
        rows = list(csv.reader(open(args.ours)))[1:]
        ours = np.array([[float(v) for v in r[3:]] for r in rows[30 : 30 + count]])
        report("ours vs reference", ours, reference, silent)
        report("ours vs float64", ours, f64, silent)


if __name__ == "__main__":
    main()
