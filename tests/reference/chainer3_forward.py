"""Runs the authors' network in Chainer 3.0.0 on NumPy 1.23.5, as their script does (one window
per call), and compares with their reference outputs: on this kind of machine it reproduces
`raw_eval.npy` and `raw_train.npy` bit for bit, which shows the reference files are plain
Chainer float32 with the semantics of ../shared/data/skeleton-pianist-2019/README.md. With
--ours it also compares our CLI's raw CSV with the reference.

    python tests/reference/chainer3_forward.py song_wo_words [--train] [--ours raw.csv]

With --midi it reads a MIDI file as the authors' code does instead (pretty_midi 0.2.8 on mido
1.2.9: the notes of `PrettyMIDI(path).instruments[0]`, a piano roll of frames trunc(t / (1/30))
in float64 where a note covers [onset frame, offset frame) and the piece has
trunc(max offset / (1/30)) frames), and writes what the tests compare: --roll-out DIR the frame count and
the roll's runs as DIR/STEM.roll.json (no weights involved; the committed
tests/reference/multitrack/*.roll.json), --out-dir DIR the eval-mode `raw_eval.npy`, the
7-frame zero-padded `smoothed_eval.npy` and the truncated `pixels_eval.npy` with the 30-frame
margins in DIR/STEM/, as in the shared reference folders (on the four shared examples these
equal the shared references bit for bit):

    python tests/reference/chainer3_forward.py --midi tests/reference/multitrack/*.mid \
        [--roll-out tests/reference/multitrack] [--out-dir DIR] [--data ../shared/data/skeleton-pianist-2019]

`raw.csv` from: pianist generate X.mid --model chainer:model.npz --compat-2019 \
    --coords normalized --no-smooth [--batch-norm-per-window] --out raw.csv

Chainer 3 needs an old setuptools to install on Python 3.11 (a manual check, not run by
`cargo test`):

    python3 -m venv /tmp/chainerenv
    /tmp/chainerenv/bin/pip install numpy==1.23.5 "setuptools<70" wheel six filelock "protobuf<4"
    /tmp/chainerenv/bin/pip install --no-build-isolation chainer==3.0.0

and for --midi the pretty_midi of the authors' time (their environment.yml leaves it unpinned;
0.2.8 was current in 2019 and reads the shared examples exactly as their `notes.json`):

    /tmp/chainerenv/bin/pip install --no-build-isolation mido==1.2.9 pretty_midi==0.2.8

`cargo test -p pianist-tests --test chainer_reference` runs --midi itself with the Python of
$PIANIST_CHAINER3_PYTHON (default ../venvs/chainer3/bin/python beside the checkout).
"""
import argparse
import collections
import collections.abc
import csv
import json
import os
import warnings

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


FRAME_HOP_S = 1 / 30
MARGIN = 30


def midi_roll(path):
    """(128, n_frame) roll and the note count of the first pretty_midi instrument."""
    import pretty_midi

    with warnings.catch_warnings():
        # np.int (NumPy 1.23) and tempo events outside track 0, which pretty_midi ignores.
        warnings.simplefilter("ignore")
        notes = pretty_midi.PrettyMIDI(path).instruments[0].notes
    onset = np.array([n.start for n in notes])
    offset = np.array([n.end for n in notes])
    pitch = np.array([n.pitch for n in notes])
    roll = np.zeros((128, int(offset.max() / FRAME_HOP_S)))
    for p, on, off in zip(pitch, (onset / FRAME_HOP_S).astype("i"), (offset / FRAME_HOP_S).astype("i")):
        roll[p, on:off] = 1
    return roll, len(notes)


def roll_runs(roll):
    """Maximal runs of key-down frames: [pitch, first frame, end frame (exclusive)]."""
    runs = []
    for p in range(128):
        row = np.concatenate(([0], roll[p], [0]))
        edges = np.flatnonzero(np.diff(row))
        runs += [[p, int(a), int(b)] for a, b in zip(edges[::2], edges[1::2])]
    return runs


def run_midi(args):
    for path in args.midi:
        stem = os.path.splitext(os.path.basename(path))[0]
        roll_out = args.roll_out and os.path.join(args.roll_out, f"{stem}.roll.json")
        out_dir = args.out_dir and os.path.join(args.out_dir, stem)
        run_one_midi(path, roll_out, out_dir, args.data)


def run_one_midi(path, roll_out, out_dir, data):
    roll, note_count = midi_roll(path)
    n = roll.shape[1]
    print(f"{os.path.basename(path)}: {note_count} notes, {n} frames")
    if roll_out:
        with open(roll_out, "w") as f:
            json.dump(
                {
                    "midi": os.path.basename(path),
                    "reader": "pretty_midi 0.2.8 (mido 1.2.9) instruments[0]",
                    "notes": note_count,
                    "frames": n,
                    "runs": roll_runs(roll),
                },
                f,
            )
            f.write("\n")
    if not out_dir:
        return
    net = Net()
    chainer.serializers.load_npz(f"{data}/model.npz", net)
    x = roll.astype(np.float32)
    raw = []
    with chainer.using_config("train", False), chainer.no_backprop_mode():
        for k in range(n - 2 * MARGIN):
            raw.append(net(x[None, None, :, k : k + 2 * MARGIN]).data[0])
    raw = np.array(raw, dtype=np.float32).reshape(-1, 16)
    smoothed = raw.copy()
    for c in range(16):
        smoothed[:, c] = np.convolve(raw[:, c], np.ones(7) / 7, "same")
    padded = np.concatenate((np.zeros((MARGIN, 16)), smoothed, np.zeros((MARGIN, 16)))).reshape(-1, 8, 2)
    mean_x, mean_y, std = np.loadtxt(f"{data}/scale_factor.txt")
    pixels = padded.astype(np.float32) * std
    pixels[:, :, 0] += mean_x
    pixels[:, :, 1] += mean_y
    os.makedirs(out_dir, exist_ok=True)
    np.save(f"{out_dir}/raw_eval.npy", raw)
    np.save(f"{out_dir}/smoothed_eval.npy", smoothed)
    np.save(f"{out_dir}/pixels_eval.npy", pixels.astype(np.int32))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("piece", nargs="?")
    parser.add_argument("--train", action="store_true", help="train mode, vs raw_train.npy")
    parser.add_argument("--ours")
    parser.add_argument("--midi", nargs="+", help="read MIDI files as the authors' code does")
    parser.add_argument("--roll-out", help="with --midi: write STEM.roll.json (frames, roll runs) here")
    parser.add_argument("--out-dir", help="with --midi: write the model's outputs to DIR/STEM/")
    parser.add_argument("--data", default=DATA, help="the shared data folder")
    args = parser.parse_args()
    if args.midi:
        return run_midi(args)
    if not args.piece:
        parser.error("a piece name or --midi is required")
    net = Net()
    chainer.serializers.load_npz(f"{args.data}/model.npz", net)
    roll = np.load(f"{args.data}/reference/{args.piece}/pianoroll.npy").astype(np.float32)
    reference = np.load(f"{args.data}/reference/{args.piece}/raw_{'train' if args.train else 'eval'}.npy")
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
