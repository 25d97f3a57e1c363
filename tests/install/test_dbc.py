#!/usr/bin/env python3
"""config/stagectl.dbc against the codec: tools/dbc-decode (which reads the DBC) must give the
values the project's codec gives, for a candump log of the protocol's golden frames
(tests/install/candump.log) and for a log of random frames the codec encoded (the whole field
ranges, extremes included). Integers (raw counts, sequence, bits) must be equal; the physical
values may differ by the last bits only: the DBC multiplies by its factor (1e-10 m, 1e-6 N), the
codec divides by encoder.counts_per_meter and multiplies by actuator.newton_per_count.

If python-can is importable, its candump reader (can.CanutilsLogReader) must read the same
frames from the log as dbc-decode does.

Usage: test_dbc.py SOURCE_DIR CODEC_CANDUMP_BINARY SCRATCH_DIR
"""

import json
import math
import os
import subprocess
import sys

source, codec, scratch = sys.argv[1:4]
decoder = os.path.join(source, "tools", "dbc-decode")
dbc = os.path.join(source, "config", "stagectl.dbc")
failures = []


def check(condition, message):
    if not condition:
        failures.append(message)


def dbc_decode(log):
    out = subprocess.run([sys.executable, decoder, "--dbc", dbc, "--json", log], check=True,
                         capture_output=True, text=True).stdout
    return [json.loads(line) for line in out.splitlines()]


def close(a, b):
    # A few ulps: a multiplication by 1e-10 against a division by 1e10.
    return math.isclose(a, b, rel_tol=2e-15, abs_tol=0.0)


def compare(log, expected, what):
    decoded = dbc_decode(log)
    check(len(decoded) == len(expected),
          f"{what}: dbc-decode gave {len(decoded)} frames, the codec {len(expected)}")
    for i, (d, e) in enumerate(zip(decoded, expected)):
        where = f"{what}, frame {i + 1}"
        check(d["message"] == e["message"], f"{where}: {d['message']} != {e['message']}")
        for name, value in e["raw"].items():
            check(d["raw"].get(name) == value,
                  f"{where}: {name} raw {d['raw'].get(name)} != codec {value}")
        if e["message"] == "Encoder":
            check(close(d["signals"]["Position"], e["position_m"]),
                  f"{where}: Position {d['signals']['Position']!r} m != codec {e['position_m']!r} m")
            check(d["raw"]["StatusReserved"] == 0, f"{where}: reserved status bits set")
        else:
            check(close(d["signals"]["Force"], e["force_n"]),
                  f"{where}: Force {d['signals']['Force']!r} N != codec {e['force_n']!r} N")
    return decoded


# 1. The recorded log: the codec decodes it, dbc-decode must agree frame by frame.
log = os.path.join(source, "tests", "install", "candump.log")
codec_out = subprocess.run([codec, "decode", log], check=True, capture_output=True,
                           text=True).stdout
expected = [json.loads(line) for line in codec_out.splitlines()]
check(len(expected) >= 18, f"the codec accepted only {len(expected)} frames of {log}")
decoded = compare(log, expected, "candump.log")
# Spot checks against docs/protocol.md's golden table (so that an agreeing but wrong pair
# of decoders fails too): position -1 count, force INT32_MIN, sequence 0xabcd.
check(decoded and decoded[0]["raw"]["Position"] == -1, "golden row 1: position -1 count")
check(any(d["raw"].get("Force") == -2**31 for d in decoded), "golden: force INT32_MIN")
check(any(d["raw"].get("Sequence") == 0xABCD and d["raw"].get("EncoderFault") == 1
          and d["raw"].get("DriveEnabled") == 1 for d in decoded),
      "golden: seq 0xabcd, encoder fault + enabled")
check(any(d["message"] == "Encoder" and close(d["signals"]["Position"], 1e-7) for d in decoded),
      "1000 counts must read as 1e-7 m (1e10 counts per metre)")

# 2. Random frames encoded by the codec (classic and FD) decode to what was encoded.
os.makedirs(scratch, exist_ok=True)
generated = subprocess.run([codec, "encode", "2000", "7"], check=True, capture_output=True,
                           text=True).stdout.splitlines()
random_log = os.path.join(scratch, "random.log")
with open(random_log, "w", encoding="utf-8") as f:
    f.write("\n".join(line.split(" # ")[0] for line in generated) + "\n")
compare(random_log, [json.loads(line.split(" # ")[1]) for line in generated], "random frames")

# 3. python-can's reader of candump logs (can.CanutilsLogReader) sees the same frames, with the
# same bytes. python-can is Debian's python3-can: run it with /usr/bin/python3 when this
# interpreter (another python3 first on PATH) does not have it.
PYTHON_CAN = """
import can, json, sys
print(json.dumps([[m.arbitration_id, bool(m.is_fd), bytes(m.data).hex()]
                  for m in can.CanutilsLogReader(sys.argv[1]) if not m.is_error_frame]))
"""
reader = None
for python in (sys.executable, "/usr/bin/python3"):
    run = subprocess.run([python, "-c", PYTHON_CAN, log], capture_output=True, text=True)
    if run.returncode == 0:
        reader = json.loads(run.stdout)
        break
if reader is None:
    print("test_dbc: python-can is not installed (python3-can): its reader not compared")
else:
    known = [r for r in reader if r[0] in (0x181, 0x201)]
    check(len(known) == len(decoded), f"python-can read {len(known)} frames, dbc-decode {len(decoded)}")
    print(f"test_dbc: python-can read the same {len(known)} frames")
    for r, d in zip(known, decoded):
        check(r == [d["id"], d["fd"], d["data"]], f"python-can read {r}, dbc-decode {d}")

for f in failures[:20]:
    print("FAIL:", f)
print(f"test_dbc: {len(failures)} failures")
sys.exit(1 if failures else 0)
