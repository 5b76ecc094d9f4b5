#!/usr/bin/env python3
"""UDP/OSC listener for the Ardour smoke test (tests/daw/ardour_vst3_smoke.sh).

Receives the Skeleton Pianist OSC bundles (parsed by hand, no python-osc needed), records
every /pianist/skeleton message and checks the stream. Runs until SIGTERM/SIGINT or
--timeout, then prints a one-line summary (and --json details) and exits 0 on success,
1 on a failed check, 2 when the socket cannot be bound.
"""
import argparse
import json
import math
import os
import signal
import socket
import struct
import sys
import time


def _str(buf, off):
    end = buf.index(b"\0", off)
    s = buf[off:end].decode("utf-8", "replace")
    return s, (end + 4) & ~3


def parse_message(buf):
    addr, off = _str(buf, 0)
    if off >= len(buf) or buf[off:off + 1] != b",":
        return addr, []
    tags, off = _str(buf, off)
    args = []
    for t in tags[1:]:
        if t == "i":
            args.append(struct.unpack_from(">i", buf, off)[0]); off += 4
        elif t == "f":
            args.append(struct.unpack_from(">f", buf, off)[0]); off += 4
        elif t == "d":
            args.append(struct.unpack_from(">d", buf, off)[0]); off += 8
        elif t == "h":
            args.append(struct.unpack_from(">q", buf, off)[0]); off += 8
        elif t == "s":
            s, off = _str(buf, off); args.append(s)
        elif t in "TFNI":
            args.append({"T": True, "F": False, "N": None, "I": math.inf}[t])
        else:
            raise ValueError("unsupported OSC type tag %r" % t)
    return addr, args


def parse_packet(buf, out):
    """Appends (address, args, in_bundle) for every message in an OSC packet."""
    if buf.startswith(b"#bundle\0"):
        off = 16  # "#bundle\0" + 8-byte time tag
        while off + 4 <= len(buf):
            (size,) = struct.unpack_from(">i", buf, off)
            off += 4
            elem = buf[off:off + size]
            off += size
            if elem.startswith(b"#bundle\0"):
                parse_packet(elem, out)
            else:
                a, args = parse_message(elem)
                out.append((a, args, True))
    else:
        a, args = parse_message(buf)
        out.append((a, args, False))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=9000)
    ap.add_argument("--ready", help="file to create once the socket is bound")
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--bpm", type=float, default=120.0, help="session tempo")
    ap.add_argument("--min-rolling-seconds", type=float, default=5.0,
                    help="minimum span of host time covered by one contiguous run of frames")
    ap.add_argument("--json", help="write details here")
    ap.add_argument("--result", help="key=value file of the Ardour session (ardour_vst3_smoke.lua): "
                    "the frame sent when the transport was stopped is compared with Ardour's playhead")
    ap.add_argument("--expect-offset", type=float, default=None,
                    help="expected frame time - playhead at the stop, in seconds (default: minus the "
                    "plugin latency from --result: Ardour passes the playhead itself, and a live-mode "
                    "pose belongs to one latency earlier)")
    a = ap.parse_args()

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((a.host, a.port))
    except OSError as e:
        print("LISTENER FAIL: cannot bind %s:%d: %s" % (a.host, a.port, e))
        return 2
    sock.settimeout(0.2)
    if a.ready:
        open(a.ready, "w").close()

    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))

    frames = []   # (frame, seconds, beats, xy[16], joints_in_same_bundle)
    status = []
    other = {}
    errors = []
    packets = 0
    t_end = time.time() + a.timeout
    while not stop and time.time() < t_end:
        try:
            buf = sock.recv(65536)
        except socket.timeout:
            continue
        except InterruptedError:
            continue
        packets += 1
        msgs = []
        try:
            parse_packet(buf, msgs)
        except Exception as e:  # malformed packet
            errors.append("malformed packet: %s" % e)
            continue
        joints = sum(1 for m in msgs if m[0].startswith("/pianist/joint/"))
        for addr, args, in_bundle in msgs:
            if addr == "/pianist/skeleton":
                if len(args) != 19 or not isinstance(args[0], int):
                    errors.append("bad /pianist/skeleton args: %r" % (args,))
                    continue
                frames.append((args[0], args[1], args[2], args[3:], joints, time.monotonic()))
            elif addr == "/pianist/status":
                status.append(args)
            elif not addr.startswith("/pianist/joint/"):
                other[addr] = other.get(addr, 0) + 1
    sock.close()

    fps = 30.0
    bps = a.bpm / 60.0
    # Contiguous runs: the next frame index is exactly +1. Transport start/stop and the
    # free-running clock while stopped may restart the index, so checks apply per run.
    runs = []
    cur = []
    for f in frames:
        if cur and f[0] != cur[-1][0] + 1:
            runs.append(cur); cur = []
        cur.append(f)
    if cur:
        runs.append(cur)
    # rolling runs: host beats present (>= 0) and following the tempo
    best = max(runs, key=len) if runs else []
    nonmono = sum(1 for x, y in zip(frames, frames[1:]) if y[0] <= x[0])

    bad_xy = sum(1 for f in frames for v in f[3] if not (math.isfinite(v) and -1e-6 <= v <= 1 + 1e-6))
    bad_joints = sum(1 for f in frames if f[4] != 8)
    max_dt_err = 0.0
    max_beat_err = 0.0
    beat_offset = None
    if len(best) >= 2:
        for x, y in zip(best, best[1:]):
            max_dt_err = max(max_dt_err, abs((y[1] - x[1]) - 1.0 / fps))
        beat_offset = best[0][2] - bps * best[0][1]
        for f in best:
            max_beat_err = max(max_beat_err, abs(f[2] - bps * f[1] - beat_offset))
    span = (best[-1][1] - best[0][1]) if len(best) >= 2 else 0.0
    motion = 0.0
    if len(best) >= 2:
        motion = max(max(f[3][k] for f in best) - min(f[3][k] for f in best) for k in range(16))

    # Alignment with Ardour's playhead: the last frame that had arrived when the session
    # requested the stop (after that the plugin's free-running clock continues the run).
    res = {}
    if a.result and os.path.exists(a.result):
        for line in open(a.result):
            if "=" in line:
                k, v = line.rstrip("\n").split("=", 1)
                res[k] = v
    align = None
    try:
        stop_us = int(res["mono_stop"])
        playhead = float(res["transport_seconds"])
        at_stop = [f for f in best if f[5] * 1e6 <= stop_us]
        if at_stop:
            align = at_stop[-1][1] - playhead
        if a.expect_offset is None:
            a.expect_offset = -float(res["latency_samples"]) / float(res["sample_rate"])
    except (KeyError, ValueError):
        pass
    if a.expect_offset is None:
        a.expect_offset = 0.0

    checks = {
        "frames received": len(frames) > 0,
        "contiguous run covers >= %.1f s of host time" % a.min_rolling_seconds: span >= a.min_rolling_seconds,
        "host seconds advance 1/30 s per frame (err < 1 ms)": len(best) >= 2 and max_dt_err < 1e-3,
        "host beats = %.3g x seconds (+ const, err < 0.01 beat)" % bps: beat_offset is not None and max_beat_err < 0.01,
        "beats follow the session from its start (offset < 0.01 beat)": beat_offset is not None and abs(beat_offset) < 0.01,
        "coordinates finite in 0..1": bad_xy == 0,
        "8 /pianist/joint/* per bundle": bad_joints == 0,
        "no malformed packets": not errors,
    }
    if a.result:
        checks["frame time at the stop = Ardour playhead %+.3f s (+-0.15 s)" % a.expect_offset] = \
            align is not None and abs(align - a.expect_offset) < 0.15
    ok = all(checks.values())
    first = best[0] if best else None
    last = best[-1] if best else None
    summary = ("{verdict}: {n} /pianist/skeleton frames in {p} packets, {r} run(s); longest run "
               "frames {f0}..{f1} = {span:.2f} s host time, beats {b0:.3f}..{b1:.3f} "
               "(beats - {bps:g}*s offset {off}, max err {be:.2g}), dt err max {de:.2g} s, "
               "xy out of range {bx}, status msgs {st}, index restarts {nm}, frame time - playhead at stop {al}").format(
        verdict="PASS" if ok else "FAIL", n=len(frames), p=packets, r=len(runs),
        f0=first[0] if first else "-", f1=last[0] if last else "-", span=span,
        b0=first[2] if first else float("nan"), b1=last[2] if last else float("nan"),
        bps=bps, off=("%.4f" % beat_offset) if beat_offset is not None else "-",
        be=max_beat_err, de=max_dt_err, bx=bad_xy, st=len(status), nm=nonmono,
        al=("%+.3f s" % align) if align is not None else "-")
    print(summary)
    for k, v in checks.items():
        if not v:
            print("  failed check: " + k)
    for e in errors[:5]:
        print("  " + e)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({
                "ok": ok, "checks": checks, "frames": len(frames), "packets": packets,
                "runs": [(r[0][0], r[-1][0], r[0][1], r[-1][1], r[0][2], r[-1][2]) for r in runs],
                "status": status[-5:], "other": other, "errors": errors[:20],
                "first_frames": [f[:3] for f in frames[:5]],
                "last_frames": [f[:3] for f in frames[-5:]],
                "motion_range": motion,
                "arrival_monotonic_us": [(f[0], f[1], int(f[5] * 1e6)) for f in (best[:1] + best[-1:])],
            }, fh, indent=1)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
