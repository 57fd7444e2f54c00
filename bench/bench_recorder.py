"""Recorder throughput and cost, and analysis speed.

1. Saturation: a publisher process sends N joint_states-sized messages as fast as it can; the
   recorder writes them. Baseline in the same run: the same serialized messages written by the
   mcap Writer directly, no ROS.
2. Suite rates: `fivebar run --case D --record` (1 kHz); the recorder's own CPU share as it
   reports it, and the run's real-time factor with and without recording.
3. `fivebar analyze` time per million messages on that recording.

    .venv/bin/python bench/bench_recorder.py [--n 20000]
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

BIN = os.path.dirname(sys.executable)


def env(domain):
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                RMW_FASTRTPS_PUBLICATION_MODE="SYNCHRONOUS", AMENT_PREFIX_PATH=sys.prefix)


PUBLISHER = r'''
import sys, time, rclpy
from sensor_msgs.msg import JointState
from fivebar_common.ros_node import QOS_STREAM
n_msgs = int(sys.argv[1])
rclpy.init()
node = rclpy.create_node("bench_pub")
pub = node.create_publisher(JointState, "joint_states", QOS_STREAM)
while pub.get_subscription_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(1.0)
m = JointState()
m.name = ["motor_1", "motor_2", "joint_a", "joint_e", "joint_b", "joint_d"]
m.position = [0.1] * 6; m.velocity = [0.2] * 6; m.effort = [0.3] * 6
t0 = time.monotonic()
for i in range(n_msgs):
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(i * 1000000, 10**9)
    pub.publish(m)
print(time.monotonic() - t0)
time.sleep(1.0)
rclpy.try_shutdown()
'''


def saturation(n, domain, tmp):
    out = os.path.join(tmp, "sat.mcap")
    rec = subprocess.Popen([sys.executable, "-m", "fivebar_bringup.recorder", "--output", out,
                            "--topics", "joint_states",
                            "--ros-args", "-p", "use_sim_time:=false"], env=env(domain),
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(1.5)
    pub = subprocess.run([sys.executable, "-c", PUBLISHER, str(n)], env=env(domain),
                         capture_output=True, text=True)
    pub_s = float(pub.stdout.strip().splitlines()[-1])
    rec.send_signal(2)
    log = rec.communicate(timeout=30)[0]
    from mcap.reader import make_reader
    with open(out, "rb") as f:
        s = make_reader(f).get_summary()
    got = s.statistics.message_count
    size = os.path.getsize(out)
    # baseline: the same serialized messages through the mcap Writer alone
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from mcap.writer import Writer
    m = JointState()
    m.name = ["motor_1", "motor_2", "joint_a", "joint_e", "joint_b", "joint_d"]
    m.position = [0.1] * 6
    m.velocity = [0.2] * 6
    m.effort = [0.3] * 6
    data = serialize_message(m)
    t0 = time.perf_counter()
    with open(os.path.join(tmp, "base.mcap"), "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", b"")
        cid = w.register_channel("/joint_states", "cdr", sid, {})
        for i in range(n):
            w.add_message(cid, i * 1000000, data, i * 1000000, i)
        w.finish()
    base_s = time.perf_counter() - t0
    print(f"saturation, {n} JointState messages ({len(data)} "
          f"B each), publisher busy {pub_s:.3f} s:")
    print(f"  recorder wrote {got} of {n} ({100 * got / n:.1f}%), {got / pub_s:,.0f} msg/s, "
          f"{size / pub_s / 1e6:.2f} MB/s of file")
    print(f"  baseline mcap Writer alone: {n / base_s:,.0f} "
          f"msg/s ({base_s / pub_s:.3f} of the publisher's time)")
    m_cpu = re.search(r"recorder CPU ([\d.]+) s over ([\d.]+) s", log)
    if m_cpu:
        print(f"  recorder CPU {m_cpu.group(1)} s over {m_cpu.group(2)} s of its life")


def suite(domain, tmp):
    out = os.path.join(tmp, "run.mcap")
    res = {}
    for rec in (False, True):
        args = [os.path.join(BIN, "fivebar"), "run", "--case", "D", "--json", "--domain-id",
                str(domain + rec)]
        if rec:
            args += ["--record", out, "--overwrite"]
        r = subprocess.run(args, capture_output=True, text=True, env=env(domain), timeout=300)
        s = json.loads(r.stdout)
        res[rec] = (s["real_time_factor"], r.stderr)
    m_cpu = re.search(r"recorder CPU ([\d.]+) s over ([\d.]+) s \(([\d.]+)% of one core\)",
                      res[True][1])
    size = os.path.getsize(out)
    from mcap.reader import make_reader
    with open(out, "rb") as f:
        n = make_reader(f).get_summary().statistics.message_count
    print(f"suite rates (case D, 1 kHz lockstep, three processes): "
          f"{n} messages, {size / 1e6:.2f} MB recorded")
    print(f"  real-time factor without recording "
          f"{res[False][0]:.2f}x, with recording {res[True][0]:.2f}x")
    if m_cpu:
        print(f"  recorder CPU {m_cpu.group(1)} s over "
              f"{m_cpu.group(2)} s ({m_cpu.group(3)}% of one core)")
    from fivebar_bringup.analysis import analyze
    t0 = time.perf_counter()
    analyze(out)
    dt = time.perf_counter() - t0
    print(f"fivebar analyze: {dt:.2f} s for {n} messages "
          f"= {dt / n * 1e6:.1f} s per million messages")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    a = ap.parse_args()
    domain = 160 + os.getpid() % 20
    with tempfile.TemporaryDirectory() as tmp:
        saturation(a.n, domain, tmp)
        suite(domain + 2, tmp)


if __name__ == "__main__":
    main()
