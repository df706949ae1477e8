"""Soak run of the scan node on loopback DDS: a camera that restarts, bursts of images, a loaded machine.

    .venv/bin/python benchmarks/soak_ros_node.py [--minutes 10] [--rate-hz 30] [--restart-s 20] [--load 1]

The node runs as `agninav ros node` in its own process; this process is the camera (Image + CameraInfo at
``--rate-hz``, its writers deleted and made again every ``--restart-s`` seconds, a burst of 20 images back to
back every 7 s) and the consumer of /scan. ``--load N`` starts N busy processes beside them, so that
inferences get slow. At the end the node gets SIGTERM. Prints a markdown table: whether the node stayed up
and exited cleanly, scans received, all-NaN (stop) scans received while images were flowing (sent less than
the watchdog's 0.5 s before; a false stop), stamps going back, and the node's own summary (images in, frames
dropped, latency median / p99). Not part of the test suite: it runs for minutes.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from agninav.config import CalibratedCamera, PinholeCamera, load_robot
from agninav.data.sample import render_sample_frame
from agninav.ros import dds

WATCHDOG_S = 0.5


def _busy(stop_at: float) -> None:
    while time.monotonic() < stop_at:
        sum(i * i for i in range(10_000))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--rate-hz", type=float, default=30.0)
    parser.add_argument("--restart-s", type=float, default=20.0)
    parser.add_argument("--load", type=int, default=1, help="busy processes beside the node (default 1)")
    args = parser.parse_args()

    domain = 90 + os.getpid() % 40
    os.environ["CYCLONEDDS_URI"] = dds.loopback_config(domain)
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    robot = load_robot("dmr1")
    k = PinholeCamera.from_hfov(168, 126, math.radians(80))
    rgb = render_sample_frame(CalibratedCamera(k, robot.camera.mount), frame_id="f").rgb
    params = Path(f"/tmp/agninav-soak-{os.getpid()}.yaml")
    params.write_text(f"agninav_scan:\n  ros__parameters:\n    imu_topic: ''\n    watchdog_s: {WATCHDOG_S}\n")
    node = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "agninav.cli",
            "ros",
            "node",
            "--transport",
            "dds",
            "--domain-id",
            str(domain),
            "--params",
            str(params),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    end = time.monotonic() + 60 * args.minutes
    load = [mp.Process(target=_busy, args=(end,), daemon=True) for _ in range(args.load)]
    for p in load:
        p.start()
    dp = DomainParticipant(domain)
    sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
    reliable = Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)), Policy.History.KeepLast(10)
    )
    image_topic = Topic(dp, "rt/camera/image_raw", dds.Image)
    info_topic = Topic(dp, "rt/camera/camera_info", dds.CameraInfo)
    scans = DataReader(dp, Topic(dp, "rt/scan", dds.LaserScan), qos=reliable)
    info = dds.camera_info(k)
    h, w, _ = rgb.shape
    data = rgb.ravel().tolist()
    received, false_stops, after_restart, stamps_back, last_sent, last_stamp, restarts = 0, 0, 0, 0, -math.inf, -1, 0
    up, restarted_at = False, -math.inf
    writers = None
    next_restart, next_burst, next_frame = time.monotonic(), time.monotonic() + 7.0, time.monotonic()
    while time.monotonic() < end and node.poll() is None:
        now = time.monotonic()
        if now >= next_restart:
            if writers is not None:
                for wr in writers:
                    wr.__del__()  # the camera driver goes away; a new one comes up
                restarts += 1
                restarted_at = now
            writers = (DataWriter(dp, image_topic, qos=sensor), DataWriter(dp, info_topic, qos=sensor))
            next_restart = now + args.restart_s
        burst = 20 if now >= next_burst else 1
        if now >= next_burst:
            next_burst = now + 7.0
        if now >= next_frame or burst > 1:
            for _ in range(burst):
                writers[1].write(info)
                writers[0].write(
                    dds.Image(dds.make_header(time.time_ns(), "camera_optical"), h, w, "rgb8", 0, w * 3, data)
                )
            last_sent, next_frame = now, now + 1.0 / args.rate_hz
        for scan in scans.take(N=50):
            if not hasattr(scan, "header"):
                continue
            received += 1
            stamp = scan.header.stamp.sec * 10**9 + scan.header.stamp.nanosec
            stamps_back += stamp < last_stamp
            last_stamp = max(last_stamp, stamp)
            # A stop scan is false when an image had been sent within the watchdog time, once the node is up;
            # within 1 s of a camera restart the new writer may not be matched yet: counted apart.
            stop = np.isnan(np.asarray(scan.ranges)).all()
            up = up or not stop
            if stop and up and time.monotonic() - last_sent < WATCHDOG_S:
                if time.monotonic() - restarted_at < 1.0:
                    after_restart += 1
                else:
                    false_stops += 1
        time.sleep(0.002)
    alive = node.poll() is None
    node.send_signal(signal.SIGTERM)
    output = node.communicate(timeout=60)[0].decode()
    params.unlink(missing_ok=True)
    summary = next((line for line in output.splitlines() if line.startswith("images in")), "(no summary)")
    print(f"{args.minutes:g} min at {args.rate_hz:g} Hz, camera restarts every {args.restart_s:g} s ({restarts}), ")
    print(f"bursts of 20 images every 7 s, {args.load} busy process(es) beside the node\n")
    print(
        "| node up at the end | exit code on SIGTERM | scans received | false stop scans | stop scans < 1 s after "
        "a restart | stamps back |"
    )
    print("|---|---|---|---|---|---|")
    print(
        f"| {'yes' if alive else 'NO'} | {node.returncode} | {received} | {false_stops} | {after_restart} | "
        f"{stamps_back} |"
    )
    print(f"\nnode: {summary}")
    if "Traceback" in output:
        print("\n" + output[-3000:])


if __name__ == "__main__":
    main()
