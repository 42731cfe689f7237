#!/usr/bin/env python3
"""Write a capture with a second, independent encoder (../shared/tools/kcap.py), for
the replay acceptance test: every packet type, 240² and 480² frames, force blocks with
known loads, settings with loads, a moving stretch, and damage of every kind.

usage: foreign_capture.py OUT.kcap EXPECT.json [KCAP_DIR]

EXPECT.json lists, per FRAME that must be accepted, its seq and the loads encoded
(N per channel, or null when its force block is damaged), and the damage counts."""
import json
import os
import struct
import sys

here = os.path.dirname(os.path.abspath(__file__))
kdir = sys.argv[3] if len(sys.argv) > 3 else os.path.join(here, "..", "..", "..", "shared", "tools")
sys.path.insert(0, kdir)
import kcap  # noqa: E402

OFFSETS = [10240, -8192, 15360, 4096, -2048, 12288]
GAINS = [6.00e-6, 6.10e-6, 5.95e-6, 6.05e-6, 5.90e-6, 6.02e-6]


def codes_for(loads):
    return [int(round(OFFSETS[i] + loads[i] / GAINS[i])) for i in range(6)]


def pixels(width, seed):
    # a deterministic pattern; rows 0-3 are replaced by the force block
    row = bytes(((x * 7 + seed) & 0xFF) for x in range(width * 2))
    return row * width


def frame(seq, width, loads_list, sample_seq, lost=(), corrupt_block=False, t_us=None):
    samples = [(sample_seq + k, codes_for(l)) for k, l in enumerate(loads_list)]
    blk = kcap.encode_force_block(samples, width, corrupt_crc=corrupt_block)
    px = bytearray(pixels(width, seq))
    px[: len(blk)] = blk
    for r in lost:
        px[r * width * 2:(r + 1) * width * 2] = bytes(width * 2)
    valid = [r not in lost for r in range(width)]
    t = t_us if t_us is not None else 1_000_000 + seq * 125_000
    rexp = (width * width * 2 + 239) // 240
    return kcap.encode_frame(seq, t, width, bytes(px), rssi_dbm=-58, radio_expected=rexp,
                             radio_received=rexp - len(lost), line_valid=valid)


def main():
    out, expect_path = sys.argv[1], sys.argv[2]
    s = bytearray()
    expect = {"frames": [], "notes": "loads_n per accepted frame (mean over samples)"}
    s += b"\x00\x13garbage-at-start"
    s += kcap.encode_info("KBRX-FOREIGN", (1, 2, 3), 0xABCD1234)
    s += kcap.encode_status(5_000_000, rssi_dbm=-61, radio_ok=1000, radio_crc_fail=3,
                            frames_forwarded=10, frames_dropped=1)
    sample_seq = 100
    seq = 0
    settings = [
        {"kind": "setting", "pitch_deg": 30.0, "yaw_deg": -5.0, "tx_mm": 10.0,
         "label": "p30 y-5 t10", "medial_n": 40.0, "lateral_n": 35.0, "operator": "kept-and-ignored"},
        {"kind": "moving", "label": "platform moving"},
        {"kind": "setting", "pitch_deg": 60.0, "yaw_deg": 5.0, "tx_mm": -5.0, "label": "p60 y5 t-5"},
    ]
    for si, ann in enumerate(settings):
        s += kcap.encode_host_time(1_765_000_000_000_000 + seq * 125_000)
        s += kcap.encode_annotation(ann)
        for k in range(4):
            width = 480 if (si == 2 and k >= 2) else 240
            base = [5.0 + si, 12.5, 20.0, 7.25, 30.0 - si, 44.0]
            loads = [[b + 0.01 * j for b in base] for j in range(4)]
            lost = ()
            corrupt = False
            if si == 0 and k == 1:
                lost = (0, 57)        # force block in a lost row: rejected
            if si == 0 and k == 2:
                lost = (3, 100, 101)  # row 3 lost, block ends in row 0: accepted
            if si == 2 and k == 0:
                corrupt = True        # bad CRC-16: rejected
            s += kcap.encode_host_time(1_765_000_000_000_000 + seq * 125_000 + 40)
            pkt = frame(seq, width, loads, sample_seq, lost=lost, corrupt_block=corrupt)
            s += pkt
            ok_block = not (lost and 0 in lost) and not corrupt
            mean = [sum(l[i] for l in loads) / len(loads) for i in range(6)]
            expect["frames"].append({"frame_seq": seq, "width": width,
                                     "loads_n": mean if ok_block else None,
                                     "label": ann.get("label"), "kind": ann["kind"]})
            sample_seq += 4
            seq += 1
            if si == 1 and k == 0:
                # damage between packets: garbage with a sync-like pair, a bad CRC copy,
                # a good-CRC packet with flags, an unknown type, a short STATUS
                s += b"\xA5\x5A\xA5junk"
                bad = bytearray(frame(999, 240, [[1] * 6], 0))
                bad[5000] ^= 0xFF
                s += bad
                body = struct.pack("<BBI", 0x02, 1, 32) + bytes(32)
                s += kcap.SYNC + body + struct.pack("<I", kcap.crc32(body))
                s += kcap.encode_packet(0x44, b"xyz")
                s += kcap.encode_packet(0x02, bytes(31))
        s += kcap.encode_status(6_000_000 + si, radio_ok=2000 + si)
    s += kcap.encode_packet(0x10)
    s += kcap.encode_packet(0x11)
    s += kcap.encode_packet(0x12)
    # a frame cut off by the end of the capture
    s += frame(seq, 240, [[1.0] * 6], sample_seq)[:70_000]
    with open(out, "wb") as f:
        f.write(bytes(s))
    with open(expect_path, "w") as f:
        json.dump(expect, f)


if __name__ == "__main__":
    main()
