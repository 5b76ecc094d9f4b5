"""3-D error of a model against the procedural performer's own 3-D body on MIDI it never saw.

`pianist generate --body3d` gives the model's body: a 2-D model's skeleton lifted to the
seated body, a 3-D model's own fitted body; `embedded` there is the embedded 3-D model, so
pass `embedded-2d` for the embedded 2-D model lifted (the README's 41.1 mm) and `embedded-3d`
(or `embedded`) for the 3-D model. The performer (seed 1; `--style NAME` first picks its
style, by default `calm`, as `pianist generate`) makes its body directly.
Prints the mean joint distance in mm over all frames, and the same for the performer's own
mean 3-D pose per file (a statue), per joint too.

    python3 scripts/heldout3d.py [--style default] target/release/pianist embedded-2d \
        $(find ../shared/data/asap -name '*.mid' ! -name midi_score.mid | sort | awk 'NR%10==1')

Needs numpy.
"""
import json
import os
import subprocess
import sys
import tempfile

import numpy as np


def body(pianist, midi, out, *generator):
    subprocess.run([pianist, "generate", midi, *generator, "--body3d", "--out", out],
                   check=True, capture_output=True)
    with open(out) as f:
        motion = json.load(f)
    return np.array([frame["body_m"] for frame in motion["frames"]]), motion["body_joints"]


def main():
    args = sys.argv[1:]
    style = "calm"
    if args[:1] == ["--style"] and len(args) > 1:
        style, args = args[1], args[2:]
    if len(args) < 3:
        sys.exit("usage: heldout3d.py [--style calm|default|expressive] PIANIST MODEL MIDI...")
    pianist, model, midis = args[0], args[1], args[2:]
    error_sum, statue_sum, frames = 0.0, 0.0, 0
    with tempfile.TemporaryDirectory() as tmp:
        for i, midi in enumerate(midis):
            a, names = body(pianist, midi, os.path.join(tmp, f"a{i}.json"), "--model", model)
            b, _ = body(pianist, midi, os.path.join(tmp, f"b{i}.json"),
                        "--generator", "procedural", "--style", style)
            n = min(len(a), len(b))
            a, b = a[:n], b[:n]
            error_sum = error_sum + np.linalg.norm(a - b, axis=2).sum(0)
            statue_sum = statue_sum + np.linalg.norm(b.mean(0) - b, axis=2).sum(0)
            frames += n
    error_mm = error_sum / frames * 1000
    statue_mm = statue_sum / frames * 1000
    print(f"{len(midis)} files, {frames} frames, the {style} performer: mean joint error "
          f"{error_mm.mean():.1f} mm "
          f"(the performer's mean pose: {statue_mm.mean():.1f} mm)")
    print(" ".join(f"{n}:{e:.0f}/{s:.0f}" for n, e, s in zip(names, error_mm, statue_mm)))


if __name__ == "__main__":
    main()
