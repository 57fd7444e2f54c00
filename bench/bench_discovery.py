"""Discovery of a process that starts later, under a Fast DDS profile: a reader (a std_msgs/String
subscription, reliable, transient local, as the live view reads fivebar/plan) runs in one
process; --trials times a new process creates a writer and publishes one latched message at
once. Printed per profile: the delay from that publication to its reception (sorted), and how
often it exceeded 1 s. A participant past its initial announcements is found by a new one only
at its next periodic announcement (leaseAnnouncement), so this delay shows that period.

    .venv/bin/python bench/bench_discovery.py [--trials 25] [--load 3]
        [--profiles config/fastdds_discovery.xml,default]

--load N: N busy loops beside it (2 cores: a loaded CI). 'default': Fast DDS's own settings.
"""
import argparse
import os
import subprocess
import sys
import tempfile
import time

READER = r"""
import sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
n = Node("discovery_reader")
q = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
               reliability=ReliabilityPolicy.RELIABLE)
out = open(sys.argv[1], "a")
def cb(m):
    out.write("%.6f\n" % (time.time() - float(m.data.split()[0])))
    out.flush()
n.create_subscription(String, "discovery_probe", cb, q)
while rclpy.ok():
    rclpy.spin_once(n, timeout_sec=0.1)
"""

WRITER = r"""
import sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
n = Node("discovery_writer")
q = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
               reliability=ReliabilityPolicy.RELIABLE)
p = n.create_publisher(String, "discovery_probe", q)
p.publish(String(data=repr(time.time()) + " " + "x" * 20000))
end = time.time() + float(sys.argv[1])
while time.time() < end:
    rclpy.spin_once(n, timeout_sec=0.05)
"""

WRITER_LIFE_S = 3.5     # over the default announcement period: a late delivery still arrives


def trials(profile, n, domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    for v in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        env.pop(v, None)
    if profile != "default":
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = os.path.abspath(profile)
    with tempfile.NamedTemporaryFile("r", suffix=".txt") as out:
        reader = subprocess.Popen([sys.executable, "-c", READER, out.name], env=env)
        try:
            time.sleep(4.0)         # the reader past its own initial announcements
            for i in range(n):
                subprocess.run([sys.executable, "-c", WRITER, str(WRITER_LIFE_S)], env=env,
                               timeout=30, check=True)
                print(f"\r{profile}: trial {i + 1}/{n}", end="", file=sys.stderr, flush=True)
            print(file=sys.stderr)
        finally:
            reader.terminate()
            reader.wait(10)
        return sorted(float(x) for x in out.read().split())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=25)
    ap.add_argument("--load", type=int, default=0, help="busy loops beside the trials")
    ap.add_argument("--profiles", default="config/fastdds_discovery.xml,default")
    ap.add_argument("--domain", type=int, default=90)
    a = ap.parse_args()
    load = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(a.load)]
    try:
        for i, prof in enumerate(a.profiles.split(",")):
            d = trials(prof, a.trials, a.domain + i)
            lost = a.trials - len(d)
            print(f"{prof} (load {a.load}): {len(d)} of {a.trials} received, delay median "
                  f"{d[len(d) // 2]:.3f} s, max {d[-1]:.3f} s, over 1 s: "
                  f"{sum(x > 1.0 for x in d) + lost}; sorted: "
                  + " ".join(f"{x:.3f}" for x in d))
    finally:
        for p in load:
            p.terminate()


if __name__ == "__main__":
    main()
