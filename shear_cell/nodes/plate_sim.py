"""``plate_sim`` node: the simulated apparatus, integrated by the core; owns the cell's time.

Loads a scene (:func:`shear_cell.scenes.load_scene`), builds
:class:`shear_cell.plate.simulator.Simulator` with the seed, publishes the
resolved scene (latched ``shear_cell/scene``), then advances the simulator
on a wall-clock tick and publishes, per ground-truth sample (rate =
scene ``output.rate``), ``ground_truth/joint_states`` and
``ground_truth/friction``, and ``/clock`` after a step (at most
``clock_rate`` per second of simulated time; every node stamps its data
from message headers, /clock only drives their ``now()``). Under a
namespace the cell's nodes remap ``/clock`` to ``<namespace>/clock``
(``shear_cell.graph.plan``), so several simulated cells keep their own time.

Time: ``real_time_factor`` R > 0 advances R seconds of simulated time per
second of wall time (live changeable); R = 0 runs as fast as the graph keeps
up. In both cases the simulated time never runs more than ``max_lead``
ahead of the slowest paced peer (the nodes of ``pace_on`` that are in
``graph_nodes``, by their ``shear_cell/progress`` reports), so no reliable
queue overflows: a graph too slow for R makes the simulation slower than R
(``achieved rtf`` on /diagnostics) instead of losing messages. The motor
reports its clock, and stamps its commands ``command_latency`` (1 s) ahead
of it: the simulation runs at most ``motor_lead`` (0.9 s) ahead of it.

Start-up: plate_sim waits (saying for what) until every paced peer has
reported ready and the motor has sent its first command. If after
``startup_wait`` none of its paced peers is on the ROS graph at all, it
runs alone: no pacing, real time (R = 0 becomes 1).

Supervision: a paced peer that sends no report for ``peer_timeout`` s of
wall time (a dead or hung node; reports are repeated every 0.5 s) is named
in the log and on ``/diagnostics`` (its status STALE while it is still on
the ROS graph, ERROR once it is gone; plate_sim's ERROR). With
``on_peer_loss: stop`` (default) the run then ends cleanly, as at
``duration``, with exit code 3: at once for a peer gone from the graph
(dead), after ``hung_timeout`` for one still on it (hung, or only starved
of CPU on a loaded machine: the simulation is held meanwhile, and goes on
if it reports again); with ``wait`` the simulation stays held (visibly)
until the peer reports again. A stall of plate_sim itself (its own timer
late by more than a second) is not taken for silence of its peers.

Drive: ``motor/command`` is followed by zero-order hold from each command's
stamp (:class:`shear_cell.plate.commands.CommandFollower` calls
``Simulator.set_drive_speed``); before any command the scene's drive profile
applies. With ``duration`` > 0 the node stops at that simulated time, waits
until the graph is idle (every paced peer's progress unchanged for
``settle`` s of wall time) and exits with code 0.
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import TwistStamped
from numpy.typing import NDArray
from rclpy.executors import Executor
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header, String

from shear_cell.graph import fqn
from shear_cell.nodes import tables
from shear_cell.nodes.base import ShearCellNode
from shear_cell.nodes.entry import run
from shear_cell.nodes.flow import PeerTable
from shear_cell.nodes.stopping import PEER_LOST_EXIT
from shear_cell.plate.commands import CommandFollower
from shear_cell.plate.simulator import GroundTruth, Simulator
from shear_cell.recording.messages import joint_state_cdr
from shear_cell.scenes import load_scene, scene_to_yaml
from shear_cell.seeds import check_seed
from shear_cell.stamps import NS_PER_S, ns_to_s, s_to_ns

GT_NAMES = ("motor", "spring", "plate")
FRICTION_NAMES = ("tau_d", "tau_s")
FUTURE_COMMAND_S = 3600.0
"""A motor command stamped this far ahead of simulated time comes from a motor on wall-clock time."""


def ground_truth_cdr(gt: GroundTruth, kappa: float) -> tuple[NDArray[np.int64], list[bytes], list[bytes]]:
    """Serialize GroundTruth samples as the contract's two ground-truth topics.

    Returns
    -------
    t_ns : ndarray of int64
        Stamps (ns), ``round(t * 1e9)``.
    joints, friction : list of bytes
        CDR of ``ground_truth/joint_states`` (names motor, spring, plate:
        positions theta_D, stretch, phi (rad); velocities omega_D,
        omega_D - phi', phi' (rad/s); efforts kappa*stretch twice, tau (N m))
        and ``ground_truth/friction`` (efforts tau_d, tau_s, N m).
    """
    t_ns = np.round(np.asarray(gt.t) * 1e9).astype(np.int64)
    spring = kappa * gt.stretch
    pos = np.column_stack([gt.theta_d, gt.stretch, gt.phi])
    vel = np.column_stack([gt.omega_d, gt.omega_d - gt.v, gt.v])
    eff = np.column_stack([spring, spring, gt.tau])
    joints = joint_state_cdr(t_ns, GT_NAMES, pos, vel, eff)
    friction = joint_state_cdr(t_ns, FRICTION_NAMES, None, None, np.column_stack([gt.tau_d, gt.tau_s]))
    return t_ns, joints, friction


class PlateSim(ShearCellNode):
    """The simulated shear cell: motor shaft, spring, plate and granular friction."""

    NAME = "plate_sim"
    PARAMS = tables.PLATE_SIM

    def __init__(self) -> None:
        super().__init__()
        overrides = [o for o in self.p["scene_overrides"] if o]
        self.scene = load_scene(self.p["scene"], overrides)
        self.seed = check_seed(self.p["seed"], "seed")
        self.sim = Simulator(self.scene, self.seed)
        # load the compiled kernels now (numba cache, ~1 s) rather than in the first step;
        # a throw-away simulator, so the real one's state and stream are untouched
        Simulator(self.scene, self.seed).run(2.0 / self.scene.output.rate)
        self.kappa = float(self.scene.spring.kappa)
        self.follower = CommandFollower()
        depth = 1000
        rate = max(self.scene.output.rate, self.scene.encoder.rate)
        self.max_lead = min(float(self.p["max_lead"]), 0.9 * depth / rate)
        ns = self.get_namespace()
        self.paced = [fqn(ns, n) for n in self.p["pace_on"] if n in self.graph and n != self.NAME]
        self.peers = PeerTable(self.paced, timeout=float(self.p["peer_timeout"]))
        self.motor = fqn(ns, "motor") if "motor" in self.graph else None
        # the motor's progress is its clock: its commands are stamped command_latency ahead of it
        self._leads = {self.motor: float(self.p["motor_lead"])} if self.motor is not None else {}
        self.alone = False
        self._clock_msg = Clock()
        self._clock_period_ns = s_to_ns(1.0 / float(self.p["clock_rate"]))
        self._next_clock_ns = 0
        self._clock_sent_ns: int | None = None
        self.min_step = min(float(self.p["min_step"]), 0.5 * self.max_lead)
        self.max_step = max(float(self.p["max_step"]), self.min_step)
        self.pub_scene = self.publisher("shear_cell/scene")
        self.pub_clock = self.publisher("/clock")
        self.pub_gt = self.publisher("ground_truth/joint_states")
        self.pub_fr = self.publisher("ground_truth/friction")
        self.subscription("motor/command", self._on_command, msg_type=TwistStamped)
        self.subscription("shear_cell/progress", self._on_progress, msg_type=Header)
        self.pub_scene.publish(String(data=scene_to_yaml(self.scene, self.seed)))
        self.counters.sent["shear_cell/scene"] += 1
        self.started = False
        self.stopping = False
        """A stop signal came: no further simulation step."""
        self.finished_at: float | None = None
        self.lost: dict[str, float] = {}
        """Peers lost: name -> wall time (monotonic, s) at which the loss was noticed."""
        self._commands_seen = 0
        self._stalls = 0
        self._held_back = False
        self._born = time.monotonic()
        self._present_checked = -math.inf
        self._present: set[str] = set()
        self._supervised_at = math.inf
        self._ended_for: list[str] = []
        self._grace_until = 0.0
        self._wall_ref = 0.0
        self._sim_ref = 0.0
        self._wall_start = 0.0
        self._wall_finish: float | None = None
        self.create_timer(self.p["tick_period"], self._tick, clock=self._wall)
        self.log_info(f"scene {self.scene.name} seed {self.seed}; max_lead {self.max_lead} s; "
                      f"pacing on {self.paced}")

    # -- inputs ------------------------------------------------------------------------------
    def _on_command(self, msg: TwistStamped) -> None:
        self._commands_seen += 1
        omega = float(msg.twist.angular.z)
        if not np.isfinite(omega) or omega < 0:
            self.error(f"motor/command: omega={omega} rejected: expected finite omega >= 0 rad/s",
                       key="command omega")
            return
        stamp = int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)
        if ns_to_s(stamp) - self.sim.t > FUTURE_COMMAND_S:
            self.error(f"motor/command stamped {ns_to_s(stamp):.3f} s, {ns_to_s(stamp) - self.sim.t:.0f} s "
                       "ahead of the simulated time: the motor runs on wall-clock time; start it with "
                       "-p use_sim_time:=true", key="command future")
            return
        self.follower.add(stamp, omega)

    def _on_progress(self, msg: Header) -> None:
        t = int(msg.stamp.sec) * NS_PER_S + int(msg.stamp.nanosec)
        peer = str(msg.frame_id)
        if peer in self.lost:
            self.log_info(f"peer {peer} reports again (progress {ns_to_s(max(t, 0)):.3f} s)")
            del self.lost[peer]
        if self.peers.report(peer, t, time.monotonic()) and self.started and self.finished_at is None and (
                self.p["real_time_factor"] == 0 or self._held_back):
            # as fast as possible, or held back by the lead: step as soon as the graph
            # has caught up rather than at the next tick
            self._tick(from_progress=True)

    def apply(self, changed: dict[str, Any]) -> None:
        if "real_time_factor" in changed:
            self._wall_ref, self._sim_ref = time.monotonic(), self.sim.t

    # -- start-up ----------------------------------------------------------------------------
    def _present_peers(self) -> set[str]:
        now = time.monotonic()
        if now - self._present_checked >= 0.5:
            self._present_checked = now
            on_graph = {fqn(ns, name) for name, ns in self.get_node_names_and_namespaces()}
            self._present = on_graph & set(self.paced)
        return self._present

    def waiting_for(self) -> list[str]:
        if self.alone or not self.paced:
            return []
        never = self.peers.never_reported()
        if never and not self._present_peers() and time.monotonic() - self._born >= self.p["startup_wait"]:
            self.alone = True
            rtf = float(self.p["real_time_factor"])
            self.log_info(f"none of the paced nodes {self.paced} is on the ROS graph after "
                          f"{self.p['startup_wait']} s: running alone at real_time_factor "
                          f"{rtf if rtf > 0 else 1.0} (no pacing)")
            return []
        out = self.unmatched()
        if never:
            out.append(f"ready reports on shear_cell/progress from {never} (graph_nodes: start them, "
                       "or list only the nodes you run)")
        if self.motor is not None and self.motor in self.paced and self._commands_seen == 0:
            out.append(f"the first motor/command (from {self.motor})")
        return out

    def on_ready(self) -> None:
        self.started = True
        self._wall_ref = self._wall_start = time.monotonic()
        self._sim_ref = 0.0
        self.log_info("simulation started")

    # -- supervision ---------------------------------------------------------------------------
    def _supervise(self, now: float) -> None:
        if self.alone:
            return
        if now - self._supervised_at > 1.0:
            # plate_sim itself did not run for a while (a loaded machine): the reports that came
            # meanwhile wait in its queue; give the executor a second to take them
            self._grace_until = now + 1.0
        self._supervised_at = now
        if now < self._grace_until:
            return
        stop = self.p["on_peer_loss"] == "stop"
        for peer, silent in self.peers.silent(now).items():
            present = peer in self._present_peers()
            if peer not in self.lost:
                self.lost[peer] = now
                where = ("still on the ROS graph (hung, or starved of CPU?)" if present
                         else "gone from the ROS graph")
                action = ("holding the simulation until it reports again" if not stop
                          else "ending the run" if not present
                          else f"holding the simulation; the run ends if it is still silent in "
                               f"{self.p['hung_timeout']:g} s")
                st = self.peers.state[peer]
                self.error(f"peer {peer} lost: no progress report for {silent:.1f} s (last progress "
                           f"{ns_to_s(max(st.progress_ns or 0, 0)):.3f} s of simulated time), {where}; {action}",
                           key=f"lost {peer}")
            hung_for = now - self.lost[peer]
            if stop and self.finished_at is None and (not present or hung_for >= self.p["hung_timeout"]):
                if present:
                    self.error(f"peer {peer} still silent after {hung_for:.0f} s more; ending the run",
                               key=f"hung {peer}")
                self.exit_code = PEER_LOST_EXIT
                self._ended_for = sorted(self.lost)
                self._finish_run(now)
        if self.lost and (not stop or self.finished_at is None):
            self._log_waiting([f"progress reports of the lost peer(s) {sorted(self.lost)}"])

    def extra_statuses(self) -> list[DiagnosticStatus]:
        now = time.monotonic()
        out = []
        for peer in self.lost:
            silent = now - self.peers.state[peer].heard_at
            gone = peer not in self._present_peers()
            out.append(DiagnosticStatus(
                level=DiagnosticStatus.ERROR if gone else DiagnosticStatus.STALE, name=peer,
                message=f"no progress report for {silent:.1f} s ({'gone from' if gone else 'still on'} the "
                        f"ROS graph; seen by {self.fqn})",
                hardware_id=peer.rsplit("/", 1)[-1],
                values=[KeyValue(key="silent (s)", value=f"{silent:.1f}"),
                        KeyValue(key="reported by", value=self.fqn)]))
        return out

    # -- stepping ----------------------------------------------------------------------------
    def _rtf(self) -> float:
        rtf = float(self.p["real_time_factor"])
        return rtf if rtf > 0 or not self.alone else 1.0

    def _allowed(self) -> float:
        if self.alone:
            return math.inf
        return self.peers.bound(self.max_lead, self._leads)

    def _tick(self, from_progress: bool = False) -> None:
        if not self.started or self.stopping or not self.context.ok():
            return
        now = time.monotonic()
        self._supervise(now)
        if self.finished_at is not None:
            self._maybe_exit()
            return
        rtf = self._rtf()
        allowed = self._allowed()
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
            self._finish_run(now)
            self.log_info(f"reached duration {duration} s; waiting for the graph to settle")

    def _finish_run(self, now: float) -> None:
        if self.finished_at is None:
            self.finished_at = now
            self._wall_finish = now
            self._send_clock(s_to_ns(self.sim.t))

    def _publish_until(self, target: float, final: bool = False) -> None:
        gt = GroundTruth.concat(self.follower.advance(self.sim, target))
        if len(gt.t):
            _, joints, friction = ground_truth_cdr(gt, self.kappa)
            with self.pub_gt.handle, self.pub_fr.handle:  # raw publish, no per-message checks
                pub_gt, pub_fr = self.pub_gt.handle.publish_raw, self.pub_fr.handle.publish_raw
                for a, b in zip(joints, friction, strict=True):
                    pub_gt(a)
                    pub_fr(b)
            n = len(joints)
            self.counters.sent["ground_truth/joint_states"] += n
            self.counters.sent["ground_truth/friction"] += n
        t_ns = s_to_ns(self.sim.t)
        if t_ns >= self._next_clock_ns or final:
            self._send_clock(t_ns)

    def _send_clock(self, t_ns: int) -> None:
        if t_ns == self._clock_sent_ns:
            return
        self._clock_sent_ns = t_ns
        self._next_clock_ns = t_ns + self._clock_period_ns
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(t_ns, NS_PER_S)
        self.pub_clock.publish(self._clock_msg)
        self.counters.sent["/clock"] += 1

    def _maybe_exit(self) -> None:
        last = self.peers.last_change() if not self.alone else -math.inf
        idle = time.monotonic() - max(last, self.finished_at or 0.0)
        if idle < float(self.p["settle"]):
            return
        # a reliable writer's unacknowledged samples die with it: first make sure every
        # subscriber (the recorder above all, which may lag on a loaded machine) has them
        # (a lost peer never acknowledges: wait less)
        self.wait_acked([self.pub_gt, self.pub_fr, self.pub_clock], timeout=2.0 if self.lost else 10.0)
        why = f"peer(s) {self._ended_for} lost" if self.exit_code == PEER_LOST_EXIT else "graph idle"
        self.log_info(f"{why}; exiting at t = {self.sim.t} s")
        self.context.try_shutdown()

    def on_stop(self, executor: Executor) -> None:
        """Stopped by a signal: no further step, the final /clock, then wait until the subscribers
        have every sample (a reliable writer's unacknowledged samples die with it). Nothing to
        drain: plate_sim's inputs are the motor's commands and the progress reports."""
        self.stopping = True
        if self.started:
            self._send_clock(s_to_ns(self.sim.t))
            self.wait_acked([self.pub_gt, self.pub_fr, self.pub_clock], timeout=2.0)

    def now_ns(self) -> int:
        """plate_sim owns simulated time: its clock is the simulator's."""
        return s_to_ns(self.sim.t)

    def _wall_elapsed(self) -> float:
        if not self.started:
            return 0.0
        return (self._wall_finish or time.monotonic()) - self._wall_start

    def diagnostic_values(self) -> dict[str, Any]:
        wall = self._wall_elapsed()
        slowest, progress = self.peers.slowest() if not self.alone else ("", math.inf)
        return {"sim time (s)": f"{self.sim.t:.6f}",
                "achieved rtf": f"{self.sim.t / wall:.3f}" if wall > 0 else "0",
                "lead stalls": self._stalls, "late commands": self.follower.late,
                "applied commands": len(self.follower.applied),
                "slowest progress (s)": f"{progress:.6f}", "slowest node": slowest,
                "pacing": "alone (no paced peers)" if self.alone else ", ".join(self.paced),
                "lost peers": ", ".join(sorted(self.lost))}

    def on_shutdown(self) -> None:
        wall = self._wall_elapsed()
        print(f"plate_sim: t = {self.sim.t:.6f} s of simulated time in {wall:.3f} s of wall time "
              f"(achieved rtf {self.sim.t / wall if wall else 0:.3f}), late commands "
              f"{self.follower.late}, lead stalls {self._stalls}"
              + (f", lost peers {sorted(self.lost)}" if self.lost else ""), flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``plate_sim`` executable."""
    return run(PlateSim, argv)


if __name__ == "__main__":
    raise SystemExit(main())
