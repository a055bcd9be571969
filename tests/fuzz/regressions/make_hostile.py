#!/usr/bin/env python3
"""Writes the hand-made hostile inputs of tests/fuzz/regressions/<target>/ (issue 14's list:
sizes that overflow, offsets outside the file, duplicate names, huge declared images, truncated
data, numbers that do not fit, NaN / Inf, missing or extra columns). Rerun after changing it;
libFuzzer's own findings are added beside these files by hand (README.md)."""
import json
import os
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))


def put(target, name, data):
    os.makedirs(os.path.join(HERE, target), exist_ok=True)
    with open(os.path.join(HERE, target, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


def safetensors(header, data=b""):
    h = json.dumps(header).encode()
    return struct.pack("<Q", len(h)) + h + data


put("safetensors", "header-length-2^63", struct.pack("<Q", 1 << 63) + b"{}")
put("safetensors", "header-longer-than-file", struct.pack("<Q", 4096) + b'{"a":')
put("safetensors", "shape-bytes-overflow",
    safetensors({"w": {"dtype": "F32", "shape": [1 << 62, 1 << 62], "data_offsets": [0, 16]}}, b"\0" * 16))
put("safetensors", "negative-shape",
    safetensors({"w": {"dtype": "F32", "shape": [-4], "data_offsets": [0, 16]}}, b"\0" * 16))
put("safetensors", "offsets-outside-file",
    safetensors({"w": {"dtype": "F32", "shape": [4], "data_offsets": [0, 1 << 40]}}, b"\0" * 16))
put("safetensors", "offsets-reversed",
    safetensors({"w": {"dtype": "F32", "shape": [1], "data_offsets": [8, 4]}}, b"\0" * 16))
put("safetensors", "unknown-dtype",
    safetensors({"w": {"dtype": "F128", "shape": [1], "data_offsets": [0, 16]}}, b"\0" * 16))
put("safetensors", "duplicate-names",
    struct.pack("<Q", 104) + b'{"w":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},'
    b'"w":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}}    ' + b"\0" * 8)
put("safetensors", "metadata-not-strings", safetensors({"__metadata__": {"a": [1, 2]}}))


def png_chunk(kind, body):
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


SIG = b"\x89PNG\r\n\x1a\n"
put("image", "png-declares-1e9-pixels",
    SIG + png_chunk(b"IHDR", struct.pack(">IIBBBBB", 40000, 40000, 8, 2, 0, 0, 0)) +
    png_chunk(b"IDAT", zlib.compress(b"\0" * 64)) + png_chunk(b"IEND", b""))
put("image", "png-truncated-idat",
    SIG + png_chunk(b"IHDR", struct.pack(">IIBBBBB", 64, 64, 8, 2, 0, 0, 0)) +
    png_chunk(b"IDAT", zlib.compress(b"\0" * 200)[:20]))
put("image", "png-bad-crc",
    SIG + b"\0\0\0\x0dIHDR" + struct.pack(">IIBBBBB", 4, 4, 8, 2, 0, 0, 0) + b"\0\0\0\0")
put("image", "jpeg-soi-only", b"\xff\xd8\xff\xe0\0\x10JFIF\0")
put("image", "jpeg-sof-65535x65535",
    b"\xff\xd8\xff\xc0\0\x11\x08\xff\xff\xff\xff\x03\x01\x22\0\x02\x11\x01\x03\x11\x01\xff\xd9")
# Little-endian TIFF, one IFD declaring 1e6 x 1e6 pixels with a strip outside the file.
ifd = [(256, 4, 1, 1000000), (257, 4, 1, 1000000), (258, 3, 1, 8), (259, 3, 1, 1),
       (262, 3, 1, 1), (273, 4, 1, 1 << 30), (277, 3, 1, 1), (278, 4, 1, 1),
       (279, 4, 1, 1000000)]
tiff = b"II*\0" + struct.pack("<I", 8) + struct.pack("<H", len(ifd))
for tag, typ, count, value in ifd:
    tiff += struct.pack("<HHII", tag, typ, count, value)
put("image", "tiff-huge-strip-outside", tiff + struct.pack("<I", 0))
put("image", "empty", b"")


def riff(kind, body):
    return kind + struct.pack("<I", len(body)) + body


avih = riff(b"avih", struct.pack("<14I", 33333, 0, 0, 0x10, 1, 0, 1, 0, 32, 24, 0, 0, 0, 0))
strh = riff(b"strh", b"vidsMJPG" + struct.pack("<IHHIIIIIIIIhhhh", 0, 0, 0, 0, 1, 30, 0, 1, 0,
                                                       0xFFFFFFFF, 0, 0, 0, 32, 24))
strf = riff(b"strf", struct.pack("<IiiHH4sIiiII", 40, 32, 24, 1, 24, b"MJPG", 32 * 24 * 3, 0, 0, 0, 0))
strl = riff(b"LIST", b"strl" + strh + strf)
hdrl = riff(b"LIST", b"hdrl" + avih + strl)
frame = riff(b"00dc", b"\xff\xd8\xff\xd9")
movi = riff(b"LIST", b"movi" + frame)
idx_out = riff(b"idx1", struct.pack("<4sIII", b"00dc", 0x10, 1 << 31, 4096))
put("avi", "index-entry-outside-file", riff(b"RIFF", b"AVI " + hdrl + movi + idx_out))
put("avi", "frame-not-a-jpeg",
    riff(b"RIFF", b"AVI " + hdrl + riff(b"LIST", b"movi" + riff(b"00dc", b"not a jpeg at all"))))
put("avi", "chunk-longer-than-parent",
    b"RIFF" + struct.pack("<I", 1 << 30) + b"AVI " + b"LIST" + struct.pack("<I", 1 << 29) + b"hdrl")
put("avi", "truncated-headers", riff(b"RIFF", b"AVI " + hdrl)[:60])

put("c3vd", "pose-20-digit-numbers", "\0" + ",".join(["12345678901234567890123"] * 16) + "\n")
put("c3vd", "pose-nan-inf", "\0" + ",".join(["nan", "inf", "-inf"] + ["0"] * 12 + ["1"]) + "\n")
put("c3vd", "pose-15-columns", "\0" + ",".join(["1"] * 15) + "\n")
put("c3vd", "pose-17-columns", "\0" + ",".join(["1"] * 17) + "\n")
put("c3vd", "intrinsics-missing-keys", "\1[camera]\nwidth = 1350\nheight = 99999999999999999999\n")
put("c3vd", "intrinsics-nan", "\1width=1350\nheight=1080\ncx=nan\ncy=1\na0=inf\na1=0\na2=0\n"
    "a3=0\na4=0\nc=1\nd=0\ne=0\n")
put("c3vd", "obj-face-index-huge", "\2v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999\n")
put("c3vd", "obj-face-negative-beyond", "\2v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n")
put("c3vd", "obj-face-zero", "\2v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")

put("simcol3d", "cam-8-numbers", "\0" + "1 0 1 0 2 2 0 0\n")
put("simcol3d", "cam-two-lines", "\0" + "1 0 1 0 2 2 0 0 1\n1 0 1 0 2 2 0 0 1\n")
put("simcol3d", "cam-nan", "\0" + "nan 0 nan 0 inf inf 0 0 1\n")
put("simcol3d", "positions-nan", "\1" + "nan 0 0\n0 inf 0\n")
put("simcol3d", "positions-huge", "\1" + "1e400 0 0\n")
put("simcol3d", "quaternion-3-numbers", "\2" + "0 0 1\n")
put("simcol3d", "quaternion-zero", "\2" + "0 0 0 0\n")

put("config", "unknown-field", "seed: 1\nno_such_field: 3\n")
put("config", "deep-nesting", "model { " * 2000 + "}" * 2000)
put("config", "huge-integer", "seed: 123456789012345678901234567890\n")
put("config", "negative-updates", "adaptation { updates: -5 }\n")
put("config", "nan-learning-rate", "optimizer { peak_lr: nan }\n")
put("config", "bad-device", 'run { device: "cuda:99999999999" }\n')
put("config", "binary-garbage", bytes(range(256)))

# state_file: what a restarted trainer or gate must refuse (the fingerprint the target expects is
# "fuzz:0123456789abcdef"; each of these was read wrongly or threw before issue 14's last part).
FP = "fuzz:0123456789abcdef"


def state(metadata, tensors=None):
    header = {"__metadata__": metadata}
    data = b""
    for name, values in (tensors or {}).items():
        raw = struct.pack("<%df" % len(values), *values)
        header[name] = {"dtype": "F32", "shape": [len(values)],
                        "data_offsets": [len(data), len(data) + len(raw)]}
        data += raw
    return safetensors(header, data)


GATE = {"last_update": 3, "teacher_version": 2, "accepted": 1, "rejected": 0,
        "teacher_weights_update": 3}
put("state_file", "update-with-sign", state({"update": " +3", "fingerprint": FP}))
put("state_file", "update-20-digits", state({"update": "99999999999999999999", "fingerprint": FP}))
put("state_file", "update-negative", state({"update": "-1", "fingerprint": FP}))
put("state_file", "other-fingerprint", state({"update": "3", "fingerprint": "fuzz:other"}))
put("state_file", "gate-counter-string",  # nlohmann's value() threw type_error through Status
    state({"update": "3", "fingerprint": FP, "gate": json.dumps(dict(GATE, accepted="1"))}))
put("state_file", "gate-counter-1e300",  # a float cast to int64: undefined behaviour
    state({"update": "3", "fingerprint": FP, "gate": json.dumps(dict(GATE, rejected=1e300))}))
put("state_file", "gate-counter-negative",
    state({"update": "3", "fingerprint": FP, "gate": json.dumps(dict(GATE, teacher_version=-1))}))
put("state_file", "gate-not-reachable",  # accepted + rejected must equal the gated updates
    state({"update": "3", "fingerprint": FP, "gate": json.dumps(dict(GATE, accepted=5))}))
put("state_file", "gate-not-json", state({"update": "3", "fingerprint": FP, "gate": "{\"last"}))
put("state_file", "student-tensor-wrong-shape",
    state({"update": "3", "fingerprint": FP}, {"student.lora.A": [1.0, 2.0]}))

# service_inputs: first byte 0 control, 1 manifest, 2 reliability attributes, 3 log (then the
# update the state is at).
put("service_inputs", "control-attempt-string", "\0" + '{"attempt": "1", "teacher_version": 0}')
put("service_inputs", "control-prefetch-1e300", "\0" + '{"prefetch": 1e300}')
put("service_inputs", "control-array", "\0" + "[1, 2, 3]")
put("service_inputs", "manifest-width-string",
    "\1" + '{"source_windows": 4, "target_windows": 1, "frames": 2, "height": 4, "width": "6"}')
put("service_inputs", "manifest-missing-frames",
    "\1" + '{"source_windows": 4, "target_windows": 1, "height": 4, "width": 6}')
put("service_inputs", "reliability-frames-2^63",
    "\2" + '{"frames": 9223372036854775808, "height": 4, "width": 6, "weights_update": 0, '
    '"teacher_valid": false, "teacher_invalid_reason": "", "window_median_depth_bits": 0}')
put("service_inputs", "reliability-median-bits-negative",
    "\2" + '{"frames": 2, "height": 4, "width": 6, "weights_update": 0, '
    '"teacher_valid": false, "teacher_invalid_reason": "", "window_median_depth_bits": -1}')
DECISION = {"update": 1, "action": "hold", "action_code": 0, "q": False, "s_k": None,
            "delta_scale": None, "s_k_bits": 0, "delta_scale_bits": 0, "teacher_version": 0,
            "accepted": 0, "rejected": 0, "sup_ok": True, "scale_ok": True}
put("service_inputs", "log-action-code-7",  # cast to GateAction unchecked before
    "\3\5" + json.dumps(dict(DECISION, action_code=7)) + "\n")
put("service_inputs", "log-q-string", "\3\5" + json.dumps(dict(DECISION, q="yes")) + "\n")
put("service_inputs", "log-torn-line-then-more",
    "\3\5" + json.dumps(DECISION) + "\n" + '{"update": 2, "act' + "\n" +
    json.dumps(dict(DECISION, update=3)) + "\n")
