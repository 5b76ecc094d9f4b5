"""Writes the multi-track test MIDI files of tests/reference/multitrack/ (no dependencies).

Each file exercises one part of how the authors' code reads a MIDI file (pretty_midi 0.2.8 on
mido 1.2.9, `PrettyMIDI(path).instruments[0]`): the other tracks, the file's end and the notes
near it. The files are deterministic; rerun after changing this script, then rerun
`chainer3_forward.py --midi tests/reference/multitrack/*.mid --roll-out
tests/reference/multitrack` to refresh the `.roll.json` files.

    python3 tests/reference/make_multitrack_midi.py tests/reference/multitrack
"""
import os
import struct
import sys

TPQ = 480


def var_len(value):
    out = [value & 0x7F]
    value >>= 7
    while value:
        out.append(0x80 | (value & 0x7F))
        value >>= 7
    return bytes(reversed(out))


class Track:
    """Events at absolute ticks; equal ticks keep the order they were added in."""

    def __init__(self):
        self.events = []
        self.after_end = []

    def add(self, tick, data):
        self.events.append((tick, len(self.events), bytes(data)))

    def meta(self, tick, kind, payload=b""):
        self.add(tick, bytes([0xFF, kind]) + var_len(len(payload)) + payload)

    def name(self, text):
        self.meta(0, 0x03, text.encode())

    def tempo(self, tick, bpm):
        self.meta(tick, 0x51, struct.pack(">I", round(60e6 / bpm))[1:])

    def time_signature(self, tick, numerator, denominator_pow):
        self.meta(tick, 0x58, bytes([numerator, denominator_pow, 24, 8]))

    def program(self, tick, channel, program):
        self.add(tick, [0xC0 | channel, program])

    def on(self, tick, channel, key, velocity=80):
        self.add(tick, [0x90 | channel, key, velocity])

    def off(self, tick, channel, key, zero_velocity_on=False):
        if zero_velocity_on:
            self.add(tick, [0x90 | channel, key, 0])
        else:
            self.add(tick, [0x80 | channel, key, 64])

    def note(self, tick, length, channel, key, velocity=80):
        self.on(tick, channel, key, velocity)
        self.off(tick + length, channel, key)

    def pedal(self, tick, channel, down):
        self.add(tick, [0xB0 | channel, 64, 127 if down else 0])

    def bytes(self, end_tick=None):
        events = sorted(self.events)
        last = events[-1][0] if events else 0
        end_tick = last if end_tick is None else max(end_tick, last)
        out = bytearray()
        now = 0
        for tick, _, data in events:
            out += var_len(tick - now) + data
            now = tick
        out += var_len(end_tick - now) + b"\xff\x2f\x00"
        now = end_tick
        # Events a broken writer put behind the end-of-track event (still inside the chunk).
        for tick, data in self.after_end:
            out += var_len(tick - now) + bytes(data)
            now = tick
        return bytes(out)


def smf(format_, tracks, end_ticks=None):
    end_ticks = end_ticks or [None] * len(tracks)
    out = b"MThd" + struct.pack(">IHHH", 6, format_, len(tracks), TPQ)
    for track, end in zip(tracks, end_ticks):
        data = track.bytes(end)
        out += b"MTrk" + struct.pack(">I", len(data)) + data
    return out


def rng(seed):
    state = seed
    while True:
        state = (state * 6364136223846793005 + 1442695040888963407) % (1 << 64)
        yield state >> 33


def melody(track, channel, start, end, step, low, high, seed, gap=0.9):
    """Notes every `step` ticks from `start` to `end`, keys in low..high; returns last off."""
    r = rng(seed)
    tick = start
    last_off = start
    while tick + step <= end:
        key = low + next(r) % (high - low)
        length = max(1, int(step * gap))
        track.note(tick, length, channel, key, 50 + next(r) % 60)
        last_off = tick + length
        tick += step
    return last_off


def two_tracks(extra_near_end):
    """The issue's shape: tempo and right hand in track 0, left hand in track 1, which ends
    0.5 s later (100 bpm: 480 ticks = 0.6 s, 400 ticks = 0.5 s)."""
    rh, lh = Track(), Track()
    rh.name("Right hand")
    rh.tempo(0, 100)
    rh.time_signature(0, 3, 2)
    rh.program(0, 0, 0)
    end = 32 * TPQ
    rh_off = melody(rh, 0, TPQ // 2, end, TPQ // 2, 60, 84, 1)
    if extra_near_end:
        # A key never released, 1 s before the end of the track.
        rh.on(rh_off - 800, 0, 90, 70)
        # A grace note of zero length (note-on and note-off at one tick), 0.2 s before.
        rh.on(rh_off - 160, 0, 91, 70)
        rh.off(rh_off - 160, 0, 91)
        # A key struck again while it sounds: pretty_midi ends both notes at the one note-off.
        rh.on(rh_off - 1200, 0, 50, 60)
        rh.on(rh_off - 1000, 0, 50, 60)
        rh.off(rh_off - 900, 0, 50)
    lh.name("Left hand")
    lh.program(0, 0, 0)
    lh.pedal(0, 0, True)
    melody(lh, 0, 0, rh_off - TPQ, TPQ, 36, 55, 2, gap=0.98)
    # The left hand's last note ends 0.5 s (400 ticks) after the right hand's last note-off.
    lh.note(rh_off - TPQ, TPQ + 400, 0, 40)
    lh.pedal(rh_off + 400, 0, False)
    return smf(1, [rh, lh])


def many_tracks():
    """Five tracks: conductor, a meta-only track, a two-channel piano whose first instrument
    is the channel that releases a note first, drums, and strings that end last."""
    conductor, meta_only, piano, drums, strings = (Track() for _ in range(5))
    conductor.name("Conductor")
    conductor.tempo(0, 90)
    conductor.time_signature(0, 4, 2)
    conductor.tempo(8 * TPQ, 120)
    # A repeated tempo: pretty_midi keeps one segment, so times after it round as one.
    conductor.tempo(16 * TPQ, 120)
    conductor.tempo(24 * TPQ, 96)
    meta_only.name("Meta only")
    meta_only.meta(0, 0x01, b"no notes here")
    # A tempo event outside track 0: pretty_midi ignores it (with a warning).
    meta_only.tempo(4 * TPQ, 60)
    piano.name("Piano")
    # Channel 1 strikes first but releases late; channel 0 releases first, so pretty_midi's
    # instruments[0] is (program 0, channel 0, this track).
    piano.note(0, 6 * TPQ, 1, 36, 70)
    melody(piano, 1, 6 * TPQ, 40 * TPQ, TPQ, 38, 55, 3, gap=1.0)
    melody(piano, 0, TPQ // 4, 12 * TPQ, TPQ // 4, 60, 80, 4)
    # A program change on channel 0 while a key is held: the note belongs to the program at
    # its note-off, a new instrument, as do the notes until the program changes back.
    piano.on(12 * TPQ, 0, 72, 80)
    piano.program(12 * TPQ + 100, 0, 1)
    piano.off(13 * TPQ, 0, 72)
    melody(piano, 0, 13 * TPQ, 16 * TPQ, TPQ // 2, 60, 80, 5)
    piano.program(16 * TPQ, 0, 0)
    last = melody(piano, 0, 16 * TPQ, 36 * TPQ, TPQ // 3, 62, 86, 6)
    # Notes shorter than a frame (16 ticks = 16.7 ms at 96 bpm), the last one last of all.
    for k in range(4):
        piano.note(last + 40 * k, 16, 0, 70 + k, 90)
    piano.note(last + 200, 16, 0, 88, 90)
    drums.name("Drums")
    for k in range(0, 44 * TPQ, TPQ):
        drums.note(k, 60, 9, 36 if k % (2 * TPQ) == 0 else 38, 100)
    strings.name("Strings")
    strings.program(0, 2, 48)
    melody(strings, 2, 2 * TPQ, 44 * TPQ, 2 * TPQ, 48, 72, 7, gap=1.0)
    return smf(1, [conductor, meta_only, piano, drums, strings], [None, 50 * TPQ, None, None, None])


def drums_first():
    """The first track with notes is a drum kit on channel 9: pretty_midi reads it like any
    other instrument, so it is instruments[0]."""
    conductor, drums, piano = Track(), Track(), Track()
    conductor.tempo(0, 110)
    for k in range(0, 30 * TPQ, TPQ // 2):
        drums.note(k, 30, 9, [36, 42, 38, 42][(k // (TPQ // 2)) % 4], 90)
    melody(piano, 0, 0, 40 * TPQ, TPQ // 2, 48, 84, 8)
    return smf(1, [conductor, drums, piano])


def format0_two_channels():
    """One track, two channels: instruments are per channel. Note-offs as note-ons of
    velocity 0 (running status), and the last note-off behind the end-of-track event."""
    t = Track()
    t.tempo(0, 72)
    t.program(0, 1, 0)
    # The left hand (channel 1) strikes first and releases first.
    melody(t, 1, 0, 24 * TPQ, TPQ, 36, 55, 9, gap=0.5)
    r = rng(10)
    tick = TPQ // 3
    while tick < 24 * TPQ:
        key = 60 + next(r) % 24
        t.on(tick, 0, key, 70)
        t.off(tick + TPQ // 4, 0, key, zero_velocity_on=True)
        tick += TPQ // 3
    # A left-hand note whose note-off comes after the end-of-track event.
    t.on(25 * TPQ, 1, 41, 70)
    t.after_end.append((26 * TPQ, [0x91, 41, 0]))
    return smf(0, [t], [25 * TPQ + 10])


FILES = {
    "two_tracks.mid": lambda: two_tracks(False),
    "two_tracks_unreleased.mid": lambda: two_tracks(True),
    "many_tracks.mid": many_tracks,
    "drums_first.mid": drums_first,
    "format0_two_channels.mid": format0_two_channels,
}


def main():
    out_dir = sys.argv[1]
    os.makedirs(out_dir, exist_ok=True)
    for name, make in FILES.items():
        with open(os.path.join(out_dir, name), "wb") as f:
            f.write(make())
        print(name)


if __name__ == "__main__":
    main()
