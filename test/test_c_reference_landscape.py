"""The C reference of `shear-cell simulate` (bench/c_reference/simulate.c, exact mode) integrates the same model.

Issue 11 target 1 measures `shear-cell simulate` against that C program, so
it must compute what the simulator computes: the C port of the quenched
landscape (bench/c_reference/landscape.h) gives the values of
:class:`shear_cell.plate.landscape.Landscape` at any angle, in any query
order and on either descent path (ou, and gamma of shapes whose chi-square
draws take each branch: 0.5, 1.5, 10), and the C loop (a port of
``kernels.advance`` for rk4 at constant drive: closed-form sticks, stops
located inside the step, samples by the scheme's own step to the sample
time) gives the Simulator's ground truth sample by sample on ``paper`` and
``paper_gamma``: the same slips, at the same times, to rounding.
"""
from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from c_build import build_c

from shear_cell.plate import Simulator
from shear_cell.plate.landscape import Landscape
from shear_cell.scenes import load_scene
from shear_cell.scenes.spec import LandscapeSpec

# ground-truth record of the C program: t, theta_D, s, phi, omega_D, omega_D - v, v, kappa s, kappa s, tau, tau_d, tau_s
C_T, C_TH, C_S, C_PHI, C_V, C_TD, C_TS = 0, 1, 2, 3, 6, 10, 11


@pytest.fixture(scope="module")
def simulate_c(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_c(tmp_path_factory, "simulate.c")


def _angles(seed: int) -> np.ndarray:
    """Query angles (rad): steps of ~1e-6 rad forward, back over them, repeats, exact cell edges,
    a coarse sweep over 30 correlation angles, then jumps of ~0.3 rad to ~100 rad."""
    rng = np.random.default_rng(seed)
    fine = 0.2 + np.cumsum(rng.exponential(1e-6, 3000))
    edges = np.arange(0.0, 0.1, 1e-2)  # base-grid nodes (h0 = 1e-2 rad at a = 1)
    return np.concatenate([
        [0.0, 1e-14, 5e-13, 1e-12],
        fine, fine[::-1][:1000], fine[:200], np.repeat(fine[-1], 4),
        edges, fine[1500:1600] + 1e-12,
        np.arange(0.0, 30.0, 0.0137),
        30.0 + np.cumsum(rng.exponential(0.3, 240)),
    ])


def _c_values(exe: Path, spec: LandscapeSpec, seed: int, phi: np.ndarray, slots: str) -> np.ndarray:
    out = subprocess.run([str(exe), "--landscape", spec.law, repr(spec.D), repr(spec.a), repr(spec.shape), str(seed),
                          slots], input=phi.tobytes(), capture_output=True, check=True, timeout=60).stdout
    return np.frombuffer(out, dtype=np.float64)


@pytest.mark.parametrize(("law", "shape", "D", "a", "seed"), [
    ("ou", 10.0, 1e-3, 1.0, 1),
    ("ou", 10.0, 4e-4, 2.0, 2**62 + 12345),
    ("gamma", 10.0, 1e-3, 1.0, 1),
    ("gamma", 10.0, 4e-4, 2.0, 7),
    ("gamma", 0.5, 1e-3, 1.0, 3),  # one component: no chi-square in the refinement
    ("gamma", 1.5, 1e-3, 1.0, 4),  # three components: a squared normal in the refinement
])
def test_c_landscape_equals_python(simulate_c: Path, law: str, shape: float, D: float, a: float, seed: int) -> None:
    spec = LandscapeSpec(law=law, D=D, a=a, shape=shape)
    phi = _angles(seed % 1000)
    expected = Landscape(spec, seed)(phi)
    assert np.std(expected) > 0.3 * np.sqrt(D / a)  # a real landscape, not zeros
    for slots in ("0", "1", "alt"):
        got = _c_values(simulate_c, spec, seed, phi, slots)
        # measured: bitwise equal (the same operations, the same libm)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15 * np.sqrt(D / a), err_msg=slots)


def test_c_landscape_other_seed_differs(simulate_c: Path) -> None:
    spec = LandscapeSpec(law="gamma", D=1e-3, a=1.0, shape=10.0)
    phi = np.linspace(0.0, 20.0, 2001)
    a, b = _c_values(simulate_c, spec, 1, phi, "0"), _c_values(simulate_c, spec, 2, phi, "0")
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.5


def _c_run(exe: Path, name: str, duration: float, out: Path, mode: str = "exact") -> tuple[np.ndarray, list[str]]:
    scene = load_scene(name)
    f, ls = scene.friction, scene.landscape
    cmd = [str(exe), repr(duration), repr(scene.integrator.dt), repr(scene.spring.kappa), repr(scene.plate.inertia),
           repr(scene.drive.omega), repr(f.tau0), repr(f.gamma), repr(f.omega0), ls.law, repr(ls.D), repr(ls.a),
           repr(ls.shape), repr(scene.output.rate), "1", repr(scene.encoder.rate), repr(scene.encoder.resolution),
           "1", str(out), "-", mode]
    fields = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=60).stdout.split()
    return np.fromfile(out, dtype=np.float64).reshape(-1, 12), fields


@pytest.mark.parametrize(("name", "duration"), [("paper", 200.0), ("paper_gamma", 120.0)])
def test_c_exact_run_equals_simulator(simulate_c: Path, tmp_path: Path, name: str, duration: float) -> None:
    scene = load_scene(name)
    assert scene.integrator.scheme == "rk4" and scene.friction.static_excess == 0.0
    c, fields = _c_run(simulate_c, name, duration, tmp_path / "gt.bin")
    sim = Simulator(scene, seed=1, record_transitions=True)
    gt = sim.run(duration)
    slips = int(sim.pop_transitions().detach.sum())
    assert slips >= 20
    assert int(fields[6]) == slips
    assert c.shape[0] == len(gt)
    np.testing.assert_array_equal(c[:, C_T], gt.t)
    assert float(fields[1]) == pytest.approx(float(np.mean(gt.stuck)), abs=1e-6)  # stuck fraction, printed %.6f
    # measured: bitwise equal; the tolerances allow for another libm's rounding
    for col, ref in ((C_PHI, gt.phi), (C_S, gt.stretch), (C_TH, gt.theta_d)):
        np.testing.assert_allclose(c[:, col], ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c[:, C_V], gt.v, rtol=0, atol=1e-8)
    np.testing.assert_allclose(c[:, C_TS], gt.tau_s, rtol=0, atol=1e-10)
    np.testing.assert_allclose(c[:, C_TD], gt.tau_d, rtol=0, atol=1e-10)


def test_c_markov_mode_is_another_model(simulate_c: Path, tmp_path: Path) -> None:
    exact, _ = _c_run(simulate_c, "paper", 200.0, tmp_path / "exact.bin")
    markov, fields = _c_run(simulate_c, "paper", 200.0, tmp_path / "markov.bin", "markov")
    assert fields[6] == "-1" and markov.shape == exact.shape
    # a forward Markov draw per step is a different landscape realisation: the paths part
    assert np.max(np.abs(markov[:, C_PHI] - exact[:, C_PHI])) > 1e-3
