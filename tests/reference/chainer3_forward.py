"""Runs the authors' network in Chainer 3.0.0 on NumPy 1.23.5, as their script does (one window
per call), and compares with their reference outputs: on this kind of machine it reproduces
`raw_eval.npy` and `raw_train.npy` bit for bit, which shows the reference files are plain
Chainer float32 with the semantics of ../shared/data/skeleton-pianist-2019/README.md. With
--ours it also compares our CLI's raw CSV with the reference.

    python tests/reference/chainer3_forward.py song_wo_words [--train] [--ours raw.csv]

`raw.csv` from: pianist generate X.mid --model chainer:model.npz --compat-2019 \
    --coords normalized --no-smooth [--batch-norm-per-window] --out raw.csv

Chainer 3 needs an old setuptools to install on Python 3.11 (a manual check, not run by
`cargo test`):

    python3 -m venv /tmp/chainerenv
    /tmp/chainerenv/bin/pip install numpy==1.23.5 "setuptools<70" wheel six filelock "protobuf<4"
    /tmp/chainerenv/bin/pip install --no-build-isolation chainer==3.0.0
"""
import argparse
import collections
import collections.abc
import csv

import numpy as np

collections.Iterable = collections.abc.Iterable  # Chainer 3 predates Python 3.10
import chainer  # noqa: E402
import chainer.functions as F  # noqa: E402
import chainer.links as L  # noqa: E402

DATA = "../shared/data/skeleton-pianist-2019"


class Net(chainer.Chain):
    """The network of the data README, with the link names of `model.npz`."""

    def __init__(self):
        super().__init__()
        with self.init_scope():
            self.conv_1 = L.Convolution2D(1, 10, 5)
            self.bn_1 = L.BatchNormalization(10)
            self.conv_2 = L.Convolution2D(10, 20, 5)
            self.bn_2 = L.BatchNormalization(20)
            self.linear_1 = L.Linear(4560, 50)
            self.lstm_1 = L.LSTM(50, 128)
            self.lstm_2 = L.LSTM(128, 50)
            self.fc_out = L.Linear(50, 16)

    def __call__(self, x):
        h = F.max_pooling_2d(F.leaky_relu(self.bn_1(self.conv_1(x)), 0.2), (3, 2), (3, 2))
        h = F.max_pooling_2d(F.leaky_relu(self.bn_2(self.conv_2(h)), 0.2), 2, 2)
        h = F.leaky_relu(self.linear_1(h), 0.2)
        return self.fc_out(self.lstm_2(self.lstm_1(h)))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("piece")
    parser.add_argument("--train", action="store_true", help="train mode, vs raw_train.npy")
    parser.add_argument("--ours")
    args = parser.parse_args()
    net = Net()
    chainer.serializers.load_npz(f"{DATA}/model.npz", net)
    roll = np.load(f"{DATA}/reference/{args.piece}/pianoroll.npy").astype(np.float32)
    reference = np.load(f"{DATA}/reference/{args.piece}/raw_{'train' if args.train else 'eval'}.npy")
    out = []
    with chainer.using_config("train", args.train), chainer.no_backprop_mode():
        for k in range(roll.shape[1] - 60):
            out.append(net(roll[None, None, :, k : k + 60]).data[0])
    out = np.array(out)
    diff = np.abs(out - reference).max(axis=1)
    print(f"chainer vs reference: max {diff.max():.2e}, rows differing {(diff > 0).sum()} of {len(diff)}")
    if args.ours:
        rows = list(csv.reader(open(args.ours)))[1:]
        ours = np.array([[float(v) for v in r[3:]] for r in rows[30 : 30 + len(reference)]])
        diff = np.abs(ours - reference).max(axis=1)
        print(f"ours vs reference: max {diff.max():.2e} (frame {diff.argmax() + 30})")


if __name__ == "__main__":
    main()
