"""``plate_sim`` node: the simulated apparatus, integrated by the core; owns time.

Loads a scene (:func:`shear_cell.scenes.load_scene`), builds
:class:`shear_cell.plate.simulator.Simulator` with the seed, publishes the
resolved scene (latched ``/shear_cell/scene``), then advances the simulator
on a wall-clock tick and publishes, per ground-truth sample (rate =
scene ``output.rate``), ``/ground_truth/joint_states`` and
``/ground_truth/friction``, and ``/clock`` after a step (at most
``clock_rate`` per second of simulated time; every node stamps its data
from message headers, /clock only drives their ``now()``).

Time: ``real_time_factor`` R > 0 advances R seconds of simulated time per
second of wall time (live changeable); R = 0 runs as fast as the graph keeps
up. In both cases the simulated time never runs more than ``max_lead``
ahead of the slowest node listed in ``pace_on`` (their
``/shear_cell/progress`` reports), so no reliable queue overflows: a graph
too slow for R makes the simulation slower than R (shown on /diagnostics as
``achieved rtf``) instead of losing messages.

Drive: ``/motor/command`` is followed by zero-order hold from each command's
stamp (:class:`shear_cell.nodes.follow.CommandFollower` calls
``Simulator.set_drive_speed``); before any command the scene's drive profile
applies. With ``duration`` > 0 the node stops at that simulated time, waits
until the graph is idle (every paced node's progress unchanged for
``settle`` s of wall time) and exits with code 0.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from shear_cell.nodes.common import READY_NS, Param, ShearCellNode, ns_to_s, run, s_to_ns, stamp_to_ns
from shear_cell.nodes.follow import CommandFollower

GT_NAMES = ("motor", "spring", "plate")
FRICTION_NAMES = ("tau_d", "tau_s")


def ground_truth_cdr(gt: Any, kappa: float) -> tuple[np.ndarray, list[bytes], list[bytes]]:
    """Serialize GroundTruth samples as the contract's two ground-truth topics.

    Returns
    -------
    t_ns : ndarray of int64
        Stamps (ns), ``round(t * 1e9)``.
    joints, friction : list of bytes
        CDR of ``/ground_truth/joint_states`` (names motor, spring, plate:
        positions theta_D, stretch, phi (rad); velocities omega_D,
        omega_D - phi', phi' (rad/s); efforts kappa*stretch twice, tau (N m))
        and ``/ground_truth/friction`` (efforts tau_d, tau_s, N m).
    """
    from shear_cell.recording.messages import joint_state_cdr
    t_ns = np.round(np.asarray(gt.t) * 1e9).astype(np.int64)
    spring = kappa * gt.stretch
    pos = np.column_stack([gt.theta_d, gt.stretch, gt.phi])
    vel = np.column_stack([gt.omega_d, gt.omega_d - gt.v, gt.v])
    eff = np.column_stack([spring, spring, gt.tau])
    joints = joint_state_cdr(t_ns, GT_NAMES, pos, vel, eff)
    friction = joint_state_cdr(t_ns, FRICTION_NAMES, None, None,
                               np.column_stack([gt.tau_d, gt.tau_s]))
    return t_ns, joints, friction


class PlateSim(ShearCellNode):
    """The simulated shear cell: motor shaft, spring, plate and granular friction."""

    NAME = "plate_sim"
    PARAMS = (
        Param("scene", "paper", "scene name (shipped) or path of a scene YAML file", read_only=True),
        Param("scene_overrides", [""], "scene overrides 'section.key=value' ([''] = none)",
              read_only=True),
        Param("seed", 0, "seed of every random stream of the simulation", low=0, high=2**63 - 1,
              read_only=True),
        Param("real_time_factor", 1.0, "simulated seconds per wall second; 0 = as fast as the "
              "graph keeps up", low=0.0, high=1000.0),
        Param("duration", 0.0, "stop at this simulated time and exit when the graph is idle (s); "
              "0 = run until stopped", low=0.0, high=1e9, read_only=True),
        Param("tick_period", 0.01, "wall-clock period of simulation steps (s)",
              low=0.001, high=1.0, read_only=True),
        Param("clock_rate", 100.0, "largest rate of /clock (Hz of simulated time): one message "
              "per step, skipped when less than 1/clock_rate of simulated time passed since the "
              "last one (the final time of a run is always sent)", low=0.1, high=1e6,
              read_only=True),
        Param("min_step", 0.05, "smallest simulated time per step triggered by a progress report "
              "(real_time_factor 0, or held back by max_lead) (s), so steps are batches, not "
              "single samples (capped at max_lead / 2)", low=0.0, high=10.0, read_only=True),
        Param("max_step", 0.2, "largest simulated time per step (s): bounds the bursts of "
              "ground truth (2 messages per sample) the DDS transport must absorb at once",
              low=0.001, high=60.0, read_only=True),
        Param("max_lead", 0.8, "largest lead of simulated time over the slowest paced node (s); "
              "capped so that no topic queue (depth 1000) can fill", low=0.001, high=60.0,
              read_only=True),
        Param("pace_on", ["motor", "encoder", "torque_estimator", "statistics", "recorder"],
              "nodes whose progress bounds the simulation (those not in graph_nodes are ignored)",
              read_only=True),
        Param("settle", 1.0, "idle time of the graph before exiting after duration (s of wall "
              "time)", low=0.0, high=60.0, read_only=True),
    )

    def __init__(self) -> None:
        super().__init__()
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import String

        from shear_cell.plate.simulator import Simulator
        from shear_cell.scenes import load_scene, scene_to_yaml
        overrides = [o for o in self.p["scene_overrides"] if o]
        self.scene = load_scene(self.p["scene"], overrides)
        self.seed = int(self.p["seed"])
        self.sim = Simulator(self.scene, self.seed)
        # load the compiled kernels now (numba cache, ~1 s) rather than in the first step;
        # a throw-away simulator, so the real one's state and stream are untouched
        Simulator(self.scene, self.seed).run(2.0 / self.scene.output.rate)
        self.kappa = float(self.scene.spring.kappa)
        self.follower = CommandFollower()
        depth = 1000
        rate = max(self.scene.output.rate, self.scene.encoder.rate)
        self.max_lead = min(float(self.p["max_lead"]), 0.9 * depth / rate)
        self.pace_on = [n for n in self.p["pace_on"] if n in self.graph and n != self.NAME]
        self.progress: dict[str, int] = {}
        self._progress_changed = time.monotonic()
        self._clock_msg = Clock()
        self._clock_period_ns = s_to_ns(1.0 / float(self.p["clock_rate"]))
        self._next_clock_ns = 0
        self.min_step = min(float(self.p["min_step"]), 0.5 * self.max_lead)
        self.max_step = max(float(self.p["max_step"]), self.min_step)
        self.pub_scene = self.publisher("/shear_cell/scene")
        self.pub_clock = self.publisher("/clock")
        self.pub_gt = self.publisher("/ground_truth/joint_states")
        self.pub_fr = self.publisher("/ground_truth/friction")
        self.subscription("/motor/command", self._on_command)
        self.subscription("/shear_cell/progress", self._on_progress)
        self.pub_scene.publish(String(data=scene_to_yaml(self.scene, self.seed)))
        self.counters.sent["/shear_cell/scene"] += 1
        self.started = False
        self.finished_at: float | None = None
        self.exit_code = 0
        self._commands_seen = 0
        self._stalls = 0
        self._held_back = False
        self._wall_ref = 0.0
        self._sim_ref = 0.0
        self._wall_start = 0.0
        self._wall_finish: float | None = None
        self._last_log = time.monotonic()
        self._tick_timer = self.create_timer(self.p["tick_period"], self._tick, clock=self._wall)
        self.get_logger().info(f"scene {self.scene.name} seed {self.seed}; max_lead {self.max_lead} s; "
                               f"pacing on {self.pace_on}")

    # -- inputs ------------------------------------------------------------------------------
    def _on_command(self, msg: Any) -> None:
        self.counters.received["/motor/command"] += 1
        self._commands_seen += 1
        omega = float(msg.twist.angular.z)
        if not np.isfinite(omega) or omega < 0:
            self.error(f"/motor/command: omega={omega} rejected: expected finite omega >= 0 rad/s")
            return
        self.follower.add(stamp_to_ns(msg.header.stamp), omega)

    def _on_progress(self, msg: Any) -> None:
        self.counters.received["/shear_cell/progress"] += 1
        t = stamp_to_ns(msg.stamp)
        if self.progress.get(msg.frame_id) != t:
            self.progress[msg.frame_id] = t
            self._progress_changed = time.monotonic()
            if self.started and self.finished_at is None and (
                    self.p["real_time_factor"] == 0 or self._held_back):
                # as fast as possible, or held back by the lead: step as soon as the graph
                # has caught up rather than at the next tick
                self._tick(from_progress=True)

    def apply(self, changed: dict[str, Any]) -> None:
        if "real_time_factor" in changed:
            self._wall_ref, self._sim_ref = time.monotonic(), self.sim.t

    # -- start-up ----------------------------------------------------------------------------
    def ready_extra(self) -> bool:
        waiting = [n for n in self.pace_on if n not in self.progress]
        if "motor" in self.graph and self._commands_seen == 0:
            waiting.append("motor (first command)")
        if waiting and time.monotonic() - self._last_log > 5.0:
            self._last_log = time.monotonic()
            self.get_logger().info(f"waiting for {waiting}; unmatched {self.unmatched()}")
        return not waiting

    def on_ready(self) -> None:
        self.started = True
        self._wall_ref = self._wall_start = time.monotonic()
        self._sim_ref = 0.0
        self.get_logger().info("simulation started")

    # -- stepping ----------------------------------------------------------------------------
    def _slowest(self) -> float:
        if not self.pace_on:
            return float("inf")
        return min(ns_to_s(max(self.progress.get(n, READY_NS), 0)) for n in self.pace_on)

    def _tick(self, from_progress: bool = False) -> None:
        if not self.started:
            return
        if self.finished_at is not None:
            self._maybe_exit()
            return
        now = time.monotonic()
        rtf = float(self.p["real_time_factor"])
        allowed = self._slowest() + self.max_lead
        duration = float(self.p["duration"])
        held = False
        if rtf > 0:
            target = self._sim_ref + (now - self._wall_ref) * rtf
            held = target > allowed
            if held:
                target = allowed
        else:
            target = allowed
        if duration > 0:
            target = min(target, duration)
        final = duration > 0 and target >= duration
        if (rtf == 0 or from_progress) and target - self.sim.t < self.min_step and not final:
            return  # steps triggered by progress reports: batches of at least min_step
        if target > self.sim.t + self.max_step:  # bursts the transport absorbs
            target, final = self.sim.t + self.max_step, False
        if held:
            self._stalls += 1
            self._wall_ref, self._sim_ref = now, allowed  # no burst to catch up later
        self._held_back = held
        if target > self.sim.t:
            self._publish_until(target, final=final)
        if duration > 0 and self.sim.t >= duration:
            self.finished_at = now
            self._wall_finish = now
            self.get_logger().info(f"reached duration {duration} s; waiting for the graph to settle")

    def _publish_until(self, target: float, final: bool = False) -> None:
        from shear_cell.plate.simulator import GroundTruth
        parts = self.follower.advance(self.sim, target)
        gt = GroundTruth.concat(parts)
        if len(gt.t):
            _, joints, friction = ground_truth_cdr(gt, self.kappa)
            with self.pub_gt.handle, self.pub_fr.handle:  # raw publish, no per-message checks
                pub_gt, pub_fr = self.pub_gt.handle.publish_raw, self.pub_fr.handle.publish_raw
                for a, b in zip(joints, friction):
                    pub_gt(a)
                    pub_fr(b)
            n = len(joints)
            self.counters.sent["/ground_truth/joint_states"] += n
            self.counters.sent["/ground_truth/friction"] += n
        t_ns = s_to_ns(self.sim.t)
        if t_ns >= self._next_clock_ns or final:
            self._next_clock_ns = t_ns + self._clock_period_ns
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
            self.pub_clock.publish(self._clock_msg)
            self.counters.sent["/clock"] += 1

    def _maybe_exit(self) -> None:
        idle = time.monotonic() - max(self._progress_changed, self.finished_at or 0.0)
        if idle < float(self.p["settle"]):
            return
        # a reliable writer's unacknowledged samples die with it: first make sure every
        # subscriber (the recorder above all, which may lag on a loaded machine) has them
        self.wait_acked([self.pub_gt, self.pub_fr, self.pub_clock], timeout=10.0)
        self.get_logger().info(f"graph idle; exiting at t = {self.sim.t} s")
        self.exit_code = 0
        self.context.try_shutdown()

    def now_ns(self) -> int:
        """plate_sim owns simulated time: its clock is the simulator's."""
        return s_to_ns(self.sim.t)

    def _wall_elapsed(self) -> float:
        if not self.started:
            return 0.0
        return (self._wall_finish or time.monotonic()) - self._wall_start

    def diagnostic_values(self) -> dict[str, Any]:
        wall = self._wall_elapsed()
        return {"sim time (s)": f"{self.sim.t:.6f}",
                "achieved rtf": f"{self.sim.t / wall:.3f}" if wall > 0 else "0",
                "lead stalls": self._stalls, "late commands": self.follower.late,
                "applied commands": len(self.follower.applied),
                "slowest progress (s)": f"{self._slowest():.6f}",
                "slowest node": min(self.pace_on, key=lambda n: self.progress.get(n, READY_NS))
                if self.pace_on else ""}

    def on_shutdown(self) -> None:
        wall = self._wall_elapsed()
        print(f"plate_sim: t = {self.sim.t:.6f} s of simulated time in {wall:.3f} s of wall time "
              f"(achieved rtf {self.sim.t / wall if wall else 0:.3f}), late commands "
              f"{self.follower.late}, lead stalls {self._stalls}", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``plate_sim`` executable."""
    return run(PlateSim, argv)


if __name__ == "__main__":
    raise SystemExit(main())
