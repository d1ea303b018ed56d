"""Corrupts the cross-check's bag and MCAP file (bench/ros_crosscheck.py) at random bytes and
imports each: every outcome must be an import or an error message, never a panic.

    python3 bench/ros_fuzz.py /path/to/aoifusion   # in the folder of real1.bag, real2/, anchors.csv
"""
import random
import subprocess
import sys

binary = sys.argv[1]
random.seed(1)
for fmt, src, flag, ext in [("rosbag", "real1.bag", "--bag", "bag"), ("mcap", "real2/real2.mcap", "--file", "mcap")]:
    data = open(src, "rb").read()
    counts = {"panic": 0, "error": 0, "imported": 0}
    for _ in range(150):
        d = bytearray(data)
        for _ in range(random.choice([1, 3, 10])):
            d[random.randrange(len(d))] = random.randrange(256)
        open(f"fuzz.{ext}", "wb").write(d)
        r = subprocess.run([binary, "import", fmt, flag, f"fuzz.{ext}", "--out", "fuzz-out", "--uwb-topic", "/uwb",
                            "--anchors", "anchors.csv", "--imu-topic", "/imu", "--truth-topic", "/mocap",
                            "--height-topic", "/height"], capture_output=True, text=True)
        counts["panic" if "panicked" in r.stderr else "error" if r.returncode else "imported"] += 1
    print(fmt, counts)
