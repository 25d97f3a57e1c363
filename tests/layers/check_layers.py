#!/usr/bin/env python3
"""Fails when a file includes a layer it may not use.

The layers, lowest first, are the folders of include/stagectl/ and src/ (can/linux is a layer of
its own, the Linux side of can/). Each may include itself and the layers listed for it; the core
layers may include no shell layer and no header that does I/O, keeps time or starts threads.
Usage: check_layers.py REPO_ROOT
"""
import pathlib
import re
import sys

CORE = ["schema", "dynamics", "trajectory", "concurrency", "can", "protocol", "control", "plant",
        "learning", "kinematics", "config", "session", "sim"]
SHELL = ["os", "can/linux", "io", "emulator", "runtime"]

ALLOWED = {
    "schema": [],
    "dynamics": ["schema"],
    "trajectory": ["schema"],
    "concurrency": ["schema"],
    "can": ["schema"],
    "protocol": ["schema", "can"],
    "control": ["schema", "dynamics", "trajectory", "can", "protocol"],
    "plant": ["schema", "dynamics"],
    "learning": ["schema", "dynamics", "trajectory", "can", "protocol", "control"],
    "kinematics": ["schema"],
    "config": ["schema", "dynamics", "trajectory", "can", "protocol", "control", "plant", "learning",
               "kinematics"],
    "session": ["schema", "dynamics", "trajectory", "concurrency", "can", "protocol", "control", "plant",
                "learning", "kinematics", "config"],
    "sim": ["schema", "dynamics", "trajectory", "concurrency", "can", "protocol", "control", "plant",
            "learning", "kinematics", "config", "session"],
    "os": ["schema"],
    "can/linux": ["schema", "can", "concurrency", "os"],
    "io": CORE,
    "emulator": CORE + ["os", "can/linux"],
    # The daemon runs the servo session, not the simulator: it includes nothing from sim.
    "runtime": [l for l in CORE if l != "sim"] + ["os", "can/linux", "io", "emulator"],
    "apps": CORE + SHELL,
}

# Headers a pure core file may not include: I/O, clocks, threads, Linux and the YAML reader.
CORE_FORBIDDEN = re.compile(
    r"^(thread|mutex|condition_variable|future|chrono|ctime|time\.h|fstream|iostream|cstdio|"
    r"stdio\.h|filesystem|unistd\.h|sys/.*|linux/.*|net/.*|poll\.h|fcntl\.h|signal\.h|csignal|"
    r"systemd/.*|yaml-cpp/.*|spdlog/.*|nlohmann/.*|CLI/.*)$")

INCLUDE = re.compile(r'^\s*#\s*include\s*([<"])([^>"]+)[>"]')


def layer_of(rel: pathlib.PurePosixPath) -> str:
    parts = rel.parts
    if parts[0] == "include":
        parts = parts[2:]  # include/stagectl/<layer>/...
    else:
        parts = parts[1:]  # src/<layer>/...
    if parts[0] == "can" and len(parts) > 2 and parts[1] == "linux":
        return "can/linux"
    return parts[0]


def layer_of_include(path: str) -> str | None:
    if not path.startswith("stagectl/"):
        return None
    parts = path.split("/")[1:]
    if parts[0] == "can" and len(parts) > 2 and parts[1] == "linux":
        return "can/linux"
    return parts[0]


def main() -> int:
    root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else ".")
    problems = []
    checked = 0
    for top in ("include", "src"):
        for f in sorted((root / top).rglob("*")):
            if f.suffix not in (".hpp", ".cpp", ".h"):
                continue
            rel = pathlib.PurePosixPath(f.relative_to(root).as_posix())
            layer = layer_of(rel)
            if layer not in ALLOWED:
                problems.append(f"{rel}: folder '{layer}' is not a known layer")
                continue
            checked += 1
            for n, line in enumerate(f.read_text().splitlines(), 1):
                m = INCLUDE.match(line)
                if not m:
                    continue
                target = layer_of_include(m.group(2))
                if target is not None and target != layer and target not in ALLOWED[layer]:
                    problems.append(f"{rel}:{n}: layer '{layer}' includes '{m.group(2)}' of "
                                    f"layer '{target}' (allowed: {', '.join(ALLOWED[layer]) or 'none'})")
                if layer in CORE and m.group(1) == "<" and CORE_FORBIDDEN.match(m.group(2)):
                    problems.append(f"{rel}:{n}: core layer '{layer}' includes <{m.group(2)}> "
                                    "(the core does no I/O, keeps no time and starts no threads)")
    for p in problems:
        print(p)
    print(f"layers: {checked} files checked, {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
