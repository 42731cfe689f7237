#!/usr/bin/env python3
"""Golden vectors of receiver protocol v1, written from spec/receiver-protocol.md alone.

An implementation independent of the Rust crate: Python's zlib.crc32 for the packet
CRC-32 and a bit-at-a-time CRC-16/CCITT-FALSE written here from its definition. Only the
standard library; nothing imported from the crate or from shared/tools.

usage (from the repository root):
    python3 tests/golden/make_golden.py            # (re)writes the files in tests/golden/
    python3 tests/golden/make_golden.py --out DIR  # writes them to DIR instead

Every vector is one `NAME.hex` file (lowercase hex, 32 bytes a line) and one entry in
`vectors.json`: its type code and the field values the packet carries, which the Rust test
(tests/protocol_golden.rs) feeds to the crate's encoders and compares with what its
decoders read back. The 240x240 FRAME is 115 KB, so only its first bytes (packet header,
frame header, line-valid bitmap) are stored, in `frame_240.head.hex`, with its length and
CRC-32 in the manifest; its pixels follow the formula `pixel_formula` below.
"""
import json
import struct
import sys
import zlib
from pathlib import Path

SYNC = b"\xa5\x5a"


def crc32(data: bytes) -> int:
    return zlib.crc32(data) & 0xFFFFFFFF


def crc16_ccitt_false(data: bytes) -> int:
    """Poly 0x1021, init 0xFFFF, MSB first, no reflection, no final xor."""
    c = 0xFFFF
    for b in data:
        c ^= b << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
            c &= 0xFFFF
    return c


# the catalogue's check values: the two CRCs are the ones the spec names
assert crc32(b"123456789") == 0xCBF43926
assert crc16_ccitt_false(b"123456789") == 0x29B1


def packet(ptype: int, payload: bytes, flags: int = 0) -> bytes:
    body = bytes([ptype, flags]) + struct.pack("<I", len(payload)) + payload
    return SYNC + body + struct.pack("<I", crc32(body))


def status_payload(f) -> bytes:
    return struct.pack("<QbBHIIIII", f["receiver_time_us"], f["rssi_dbm"], f["battery_pct"], 0,
                       f["radio_ok"], f["radio_crc_fail"], f["frames_forwarded"],
                       f["frames_dropped"], f["carrier_khz"])


def info_payload(f) -> bytes:
    serial = f["serial"].encode("ascii")
    assert len(serial) <= 16
    return serial.ljust(16, b"\0") + bytes(f["firmware"]) + b"\0" + struct.pack("<I", f["device_id"])


def i24_be(code: int) -> bytes:
    assert -(1 << 23) <= code < (1 << 23)
    return (code & 0xFFFFFF).to_bytes(3, "big")


def force_block(samples) -> bytes:
    """magic "FB", count, reserved 0, samples (seq u16 LE, six i24 BE), CRC-16 BE."""
    assert len(samples) <= 16
    out = b"FB" + bytes([len(samples), 0])
    for s in samples:
        out += struct.pack("<H", s["sample_seq"]) + b"".join(i24_be(c) for c in s["codes"])
    return out + struct.pack(">H", crc16_ccitt_false(out))


def bitmap(height: int, lost) -> bytes:
    bm = bytearray((height + 7) // 8)
    for r in range(height):
        if r not in lost:
            bm[r // 8] |= 1 << (r % 8)
    return bytes(bm)


PIXEL_FORMULA = ("rows 0-3: the force block, then zeros; lost rows: all zero; any other "
                 "pixel (x, y): R5 = x % 32, G6 = (x + y) % 64, B5 = y % 32, "
                 "stored as the u16 (R5 << 11 | G6 << 5 | B5) big-endian (OV7670 order)")


def pixels(width: int, height: int, lost, block: bytes) -> bytes:
    rows = bytearray(4 * width * 2)
    rows[: len(block)] = block
    out = bytearray(rows)
    zero_row = bytes(2 * width)
    for y in range(4, height):
        if y in lost:
            out += zero_row
            continue
        out += b"".join(struct.pack(">H", (x % 32) << 11 | ((x + y) % 64) << 5 | (y % 32))
                        for x in range(width))
    for y in lost:  # a lost row is all zero bytes, the force rows too
        if y < 4:
            out[y * 2 * width:(y + 1) * 2 * width] = zero_row
    return bytes(out)


def force_block_verdict(width: int, lost, pix: bytes) -> str:
    """The spec's rejections in the checker's order: magic, count, CRC, then a lost row."""
    rows = pix[: 4 * width * 2]
    if len(rows) < 6 or rows[:2] != b"FB":
        return "magic"
    n = rows[2]
    end = 4 + 20 * n
    if n > 16 or end + 2 > len(rows):
        return "count"
    if struct.unpack(">H", rows[end:end + 2])[0] != crc16_ccitt_false(rows[:end]):
        return "crc"
    if any(r in lost for r in range((end + 1) // (2 * width) + 1)):
        return "lost_row"
    return "ok"


def frame_payload(f) -> bytes:
    w, h = f["width"], f["height"]
    hdr = struct.pack("<IQHHBbHHH", f["frame_seq"], f["device_time_us"], w, h, f["pixel_format"],
                      f["rssi_dbm"], f["radio_expected"], f["radio_received"], 0)
    block = force_block(f["force_samples"]) if f["force_samples"] is not None else b""
    return hdr + bitmap(h, set(f["lost_rows"])) + pixels(w, h, set(f["lost_rows"]), block)


def annotation_payload(obj) -> bytes:
    # compact separators and raw UTF-8: what a serde_json writer emits
    return json.dumps(obj, separators=(",", ":"), ensure_ascii=False).encode("utf-8")


def sample(seq, codes):
    return {"sample_seq": seq, "codes": codes}


FORCE_SAMPLES = [  # wraps 65535 -> 0; the 24-bit extremes; both signs
    sample(65534, [10240, -8192, 15360, 4096, -2048, 12288]),
    sample(65535, [8388607, -8388608, 0, 1, -1, 0x123456]),
    sample(0, [-0x123456, 0x7FFF00, -0x800000 + 1, 255, 256, -256]),
    sample(1, [20000, -20000, 30000, -30000, 40000, -40000]),
]


def vectors():
    v = []
    v.append(dict(name="status", type=0x02, fields=dict(
        receiver_time_us=0x0123456789ABCDEF, rssi_dbm=-71, battery_pct=87, radio_ok=0x01020304,
        radio_crc_fail=17, frames_forwarded=0xFFFFFFFF, frames_dropped=3, carrier_khz=416000)))
    v.append(dict(name="info", type=0x03, fields=dict(
        serial="KBRX-000123", firmware=[1, 0, 3], device_id=0x00C0FFEE)))
    v.append(dict(name="info_full_serial", type=0x03, fields=dict(
        serial="KBRX-0123456789A", firmware=[255, 2, 9], device_id=0xFFFFFFFE)))
    v.append(dict(name="start_stream", type=0x10, fields={}))
    v.append(dict(name="stop_stream", type=0x11, fields={}))
    v.append(dict(name="get_info", type=0x12, fields={}))
    v.append(dict(name="host_time", type=0x80, fields=dict(host_time_us=1_765_700_000_123_456)))
    v.append(dict(name="annotation_setting", type=0x81, fields=dict(json=dict(
        kind="setting", pitch_deg=30.0, yaw_deg=-5.0, tx_mm=10.0, label="p30 y-5 t10",
        medial_n=40.0, lateral_n=35.0))))
    v.append(dict(name="annotation_calibration", type=0x81, fields=dict(json=dict(
        kind="setting", label="Δ cal 5 N°", channel_n=[5.0, 0.0, 12.5, 0.25, 45.0, 1.0]))))
    v.append(dict(name="annotation_moving", type=0x81, fields=dict(json=dict(
        kind="moving", label="platform moving"))))
    frame_base = dict(pixel_format=1, rssi_dbm=-60)
    # a small frame (the parser takes any w x h with the matching length): 16 px rows are
    # 32 bytes, so a 2-sample block (66 bytes) spans rows 0..=2; rows 3 and 9 are lost,
    # which leaves the block intact
    v.append(dict(name="frame_16x16", type=0x01, fields=dict(frame_base, frame_seq=41,
        device_time_us=5_000_125, width=16, height=16, radio_expected=3, radio_received=3,
        lost_rows=[3, 9], force_samples=FORCE_SAMPLES[:2], force_block="ok")))
    # not square, to pin which u16 is the width: 20 px rows (40 bytes); lost row 1 lies
    # under the 2-sample block (rows 0..=1) and, lost, is all zeros: the block is rejected
    # (for its CRC, the first check that fails)
    v.append(dict(name="frame_20x12_lost_force_row", type=0x01, fields=dict(frame_base,
        frame_seq=0xFFFFFFFF, device_time_us=2**63 + 5, width=20, height=12, rssi_dbm=-128,
        radio_expected=3, radio_received=2, lost_rows=[1, 11], force_samples=FORCE_SAMPLES[2:],
        force_block="crc")))
    v.append(dict(name="frame_240", type=0x01, fields=dict(frame_base, frame_seq=1234,
        device_time_us=125_000 * 1234, width=240, height=240, rssi_dbm=-55,
        radio_expected=481, radio_received=478, lost_rows=[7, 100, 101, 239],
        force_samples=FORCE_SAMPLES, force_block="ok")))
    return v


def to_hex(b: bytes) -> str:
    return "".join(b[i:i + 32].hex() + "\n" for i in range(0, len(b), 32))


def main(argv):
    out = Path(__file__).resolve().parent
    if "--out" in argv:
        out = Path(argv[argv.index("--out") + 1])
        out.mkdir(parents=True, exist_ok=True)
    manifest = dict(generator="tests/golden/make_golden.py", pixel_formula=PIXEL_FORMULA,
                    vectors=[])
    for v in vectors():
        t, f = v["type"], v["fields"]
        payload = {0x01: frame_payload, 0x02: status_payload, 0x03: info_payload,
                   0x80: lambda f: struct.pack("<Q", f["host_time_us"]),
                   0x81: lambda f: annotation_payload(f["json"])}.get(t, lambda f: b"")(f)
        pkt = packet(t, payload)
        if t == 0x01:
            verdict = force_block_verdict(f["width"], set(f["lost_rows"]), payload[24 + (f["height"] + 7) // 8:])
            assert verdict == f["force_block"], (v["name"], verdict)
        entry = dict(v, length=len(pkt), crc32=crc32(pkt[2:-4]))
        if len(pkt) > 4096:  # big frames: store only the headers and bitmap
            head = pkt[:8 + 24 + (f["height"] + 7) // 8]
            entry["file"] = v["name"] + ".head.hex"
            (out / entry["file"]).write_text(to_hex(head))
        else:
            entry["file"] = v["name"] + ".hex"
            (out / entry["file"]).write_text(to_hex(pkt))
        manifest["vectors"].append(entry)
    # the force block alone, as rows 0-3 of a 240 px frame start (the rest are zeros)
    block = force_block(FORCE_SAMPLES)
    (out / "force_block.hex").write_text(to_hex(block))
    manifest["force_block"] = dict(file="force_block.hex", row_bytes=480,
                                   samples=FORCE_SAMPLES, crc16=crc16_ccitt_false(block[:-2]))
    (out / "vectors.json").write_text(json.dumps(manifest, indent=1, ensure_ascii=False) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
