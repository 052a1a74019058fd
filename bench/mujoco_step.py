"""MuJoCo's physics steps per CPU-second on MJCF files, for `gage bench --only models`,
which steps the same files in rapier in the same run and prints the ratio.

Each model is stepped from its reset state with zero control (the actuators apply no
force) for about `--seconds` of this process's CPU time. One JSON object per line:
{"name": "physics.mujoco.<file stem>", "value": steps per CPU-second, "mujoco": version}.

Usage: python bench/mujoco_step.py [--seconds S] FILE.xml [FILE.xml ...]
"""

import argparse
import json
import os
import time

import mujoco


def rate(path, seconds):
    model = mujoco.MjModel.from_xml_path(path)
    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)
    steps = 0
    start = time.process_time()
    while time.process_time() - start < seconds:
        for _ in range(100):
            mujoco.mj_step(model, data)
        steps += 100
    return steps / (time.process_time() - start)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("files", nargs="+")
    args = parser.parse_args()
    for path in args.files:
        stem = os.path.splitext(os.path.basename(path))[0]
        print(json.dumps({"name": f"physics.mujoco.{stem}", "value": rate(path, args.seconds),
                          "mujoco": mujoco.__version__}), flush=True)


if __name__ == "__main__":
    main()
