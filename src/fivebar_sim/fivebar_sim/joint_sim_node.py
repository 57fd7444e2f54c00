"""joint_sim_node: the simulated harmonic drives, a lifecycle node. Owns sim time (/clock),
integrates the plant one control period at a time with the command buffered for that period, and
publishes joint states, the end-effector position, markers of the linkage and diagnostics.

This is the ROS shell: parameters, commands, the ~/reset service and the lifecycle. The drives and
the loop that steps them are its host (fivebar_sim.drive_hosts: lockstep in this process, realtime
in a servo process of its own); what it publishes is fivebar_sim.drive_outputs. Modes, commands,
underruns, the lifecycle (configure builds the plant at initial_position, deactivate puts the
torque off and the brakes on, ~/reset clears a latched fault): docs/interface.md.
"""
from __future__ import annotations

import sys
import time

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from std_srvs.srv import Trigger

from fivebar_common.ros_interface import sec_to_ns
from fivebar_common.ros_node import Params, Rejects, Sources, main_for
from fivebar_dynamics.params import ParameterError
from fivebar_dynamics.robot_parameters import declare_drive, declare_robot

from . import drive_report as report
from . import servo
from .drive_hosts import LockstepHost, RealtimeHost
from .drive_inputs import DriveInputs
from .drive_outputs import DriveOutputs
from .plant import PlantError
from .settings import SETTINGS

# the waiting tick's re-publication while the observers are not matched yet (s of wall time): every
# re-published tick makes the planner send its horizon again
UNMATCHED_TICK_S = 0.5
HOSTS = {"lockstep": LockstepHost, "realtime": RealtimeHost}


def declare_parameters(pr: Params):
    """The drive's parameters (fivebar_sim.settings: names, units, ranges; dynamic ones)."""
    return pr.declare_all(SETTINGS)


class JointSimNode(LifecycleNode):
    def __init__(self, **kw):
        super().__init__("joint_sim_node", **kw)
        self.rejects = Rejects(self)
        self.params = Params(self, self._apply)
        self.p = declare_robot(self.params)
        self.drive_params = declare_drive(self.params)
        c = self.cfg = declare_parameters(self.params)
        self.mode = c["mode"]
        self.rate = c["rate"]
        self.period_ns = sec_to_ns(1.0 / self.rate)
        self.retry_s = c["retry_period"]
        self.max_time_ns = sec_to_ns(c["max_time"])
        self.host = None                # the drives and their loop, once configured
        self.lifecycle = "unconfigured"
        self.builds = 0                 # configurations so far: the loop runs on the latest
        self.teardown = False           # cleanup or shutdown asked: the loop drops the drives
        self.k = 0
        self.stopped = None
        self.resets = 0
        self.out = DriveOutputs(self, c)
        self.state_every = self.out.state_every
        self.inputs = DriveInputs(self, HOSTS[self.mode].takes_progress)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.sources = Sources(self)
        self.sources.watch("fivebar/joint_command")
        self.sources.watch("/clock")
        self.params.arm()
        if c["autostart"]:
            self._configure_error = None
            self.trigger_configure()
            if self._configure_error is not None:
                raise ParameterError(self._configure_error)
            self.trigger_activate()

    @property
    def t_ns(self):
        return self.k * self.period_ns

    # --- lifecycle ----------------------------------------------------------------------------
    def _build(self):
        """configure: the plant at rest at initial_position, the drive on it (inactive) and its
        host (realtime: the servo process); every count from zero."""
        c = self.cfg
        plant, drive = servo.configured_drive(self.p, self.drive_params, self.rate, c)
        drive.disable()
        self.k = 0
        self.y, self.applied = plant.y.copy(), plant.applied.copy()
        self.outputs = plant.joint_outputs()
        self.stopped = None
        self.foreign = ""
        self.out.restart(c)
        self.gate = report.StartGate(c["wait_for_subscribers"], c["start_settle"])
        self.host = HOSTS[self.mode](self, plant, drive)
        self.builds += 1
        proc = getattr(self.host, "proc", None)
        self.get_logger().info(report.configured_line(c, self.mode, self.rate,
                                                      self.drive_params.linear,
                                                      proc.pid if proc else None))

    def on_configure(self, state):
        if self.teardown:               # cleaned up, and configured again before the loop ran
            self._drop_drives()
        try:
            self._build()
        except ParameterError as e:
            self._configure_error = str(e)
            self.get_logger().error(f"configure failed: {e}")
            return TransitionCallbackReturn.FAILURE
        self.lifecycle = "inactive"
        return super().on_configure(state)

    def _set_lifecycle(self, state):
        self.lifecycle = state
        if self.host is not None:
            self.host.enable(state == "active")
            self.out.next_diag = self.t_ns

    def on_activate(self, state):
        self._set_lifecycle("active")
        self.get_logger().info(f"drives active from t = {self.t_ns * 1e-9:.6f} s: the commands "
                               f"of the periods that follow are applied")
        return super().on_activate(state)

    def on_deactivate(self, state):
        self._set_lifecycle("inactive")
        self.get_logger().warning(f"drives deactivated at t = {self.t_ns * 1e-9:.6f} s: torque "
                                  f"off, brakes on")
        return super().on_deactivate(state)

    def _end(self, lifecycle):
        """cleanup, shutdown, error: the loop drops the drives (not a callback's job)."""
        self._set_lifecycle(lifecycle)
        self.teardown = True

    def on_cleanup(self, state):
        self._end("unconfigured")
        return super().on_cleanup(state)

    def on_shutdown(self, state):
        self._end("finalized")
        return super().on_shutdown(state)

    def on_error(self, state):
        self._end("unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def _drop_drives(self):
        """After cleanup or shutdown (from the loop, not a callback): the host closed (the servo
        process ended), the plant dropped."""
        self.teardown = False
        self.host.close()
        self.host = None
        self.get_logger().info(f"drives {self.lifecycle}: plant and servo loop dropped")
        self.diagnostics()

    def on_reset(self, request, response):
        """~/reset: clear a latched fault, when the drives are active and in fault."""
        dr = self.host.status() if self.host is not None else {"state": self.lifecycle}
        msg = report.reset_refusal(self.lifecycle, self.stopped, dr["state"],
                                   self.get_fully_qualified_name())
        ok = False
        if msg is None:
            self.resets += 1
            ok = self.host.reset()
            msg = (f"fault cleared ({dr['fault']}): the commands from t = "
                   f"{self.t_ns * 1e-9:.6f} s are applied" if ok else
                   "the servo loop did not take the reset within 1 s")
            self.get_logger().info(f"~/reset: {msg}")
            self.out.next_diag = self.t_ns
        response.success, response.message = bool(ok), msg
        return response

    def _apply(self, name, value):
        """A dynamic parameter set at run time takes effect from the next period (of the
        drives as configured now, and of those configured later)."""
        if self.host is not None:
            self.host.apply(name, value, dict(self.params.values, **{name: value}))
        if name == "diagnostics_period":
            self.out.set_diagnostics_period(value, self.t_ns)
        self.get_logger().info(f"parameter {name} = {value} from t = {self.t_ns * 1e-9:.6f} s")

    # --- the loop -----------------------------------------------------------------------------
    def done(self):
        return self.stopped is not None or (self.max_time_ns and self.t_ns >= self.max_time_ns)

    def stop(self, why):
        """The plant cannot go on: said once, in the log and the diagnostics."""
        self.stopped = why
        self.get_logger().error(why)
        self.diagnostics()

    def ready(self):
        """The first period's conditions (report.StartGate) hold. Once they have, no graph
        query: the lockstep host asks every period."""
        if self.gate.open:
            return True
        is_open, matched, opened = self.gate.update(self.lifecycle == "active",
                                                    self.out.observers())
        need = self.gate.need
        if matched and need:
            self.get_logger().info(f"{need} observer(s) matched")
        if opened and need:
            self.publish_tick()             # the observers get the first state too
        return is_open

    def run(self, ex, keep_going):
        """The node's own loop (called by ros_node.spin): the host's loop on the drives of the
        latest configure; unconfigured, it serves callbacks only."""
        while keep_going():
            if self.host is None:
                self.idle(ex)
                continue
            build = self.builds

            def alive(build=build):
                return keep_going() and not self.teardown and self.builds == build

            self.publish_tick()
            self.host.run(ex, alive)
            if self.teardown:
                self._drop_drives()

    def idle(self, ex):
        """Stopped, at max_time or unconfigured: serve callbacks, refresh diagnostics on the
        wall clock."""
        ex.spin_once(timeout_sec=self.retry_s)
        if self.out.t_pub is None or time.monotonic() - self.out.t_pub > 1.0:
            self.out.t_pub = time.monotonic()
            self.diagnostics()

    def wait_tick(self, ex, timeout=None):
        """Waiting for commands: serve callbacks; re-publish the tick every retry_period (every
        UNMATCHED_TICK_S while the observers the first period waits for are not matched)."""
        ex.spin_once(timeout_sec=self.retry_s / 2 if timeout is None else timeout)
        every = self.retry_s if self.gate.matched is not None else max(self.retry_s,
                                                                       UNMATCHED_TICK_S)
        if time.monotonic() - self.out.t_pub > every:
            self.out.next_diag = self.t_ns
            self.publish_tick()

    # --- outputs ------------------------------------------------------------------------------
    def publish_tick(self):
        """The tick of the local plant's state (lockstep, and realtime before the first
        period)."""
        plant = self.host.plant
        try:
            outputs = plant.joint_outputs()
        except PlantError as e:
            self.stopped = f"plant stopped: {e}"
            self.diagnostics()
            return
        self.show(self.k, plant.y, plant.applied, outputs)

    def show(self, k, y, applied, outputs):
        """Publish the state of t_k: y (plant_kernels' layout), applied torques, outputs."""
        self.k, self.y, self.applied, self.outputs = k, y, applied, outputs
        self.out.publish()

    def diagnostics(self):
        self.out.diagnostics()

    def close(self):
        host = self.host
        if host is not None:
            host.close()
        self.diagnostics()          # the final counts, for whoever watches the run
        line = report.run_line(self.k, host) if host is not None else None
        if line:
            self.get_logger().info(line)


def main(args=None):
    sys.exit(main_for([JointSimNode], args))


if __name__ == "__main__":
    main()
