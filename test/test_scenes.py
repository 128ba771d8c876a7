"""Scenes: shipped files, validation messages, overrides, YAML round trip."""
from __future__ import annotations

import dataclasses
import math

import pytest

from shear_cell.errors import ParameterError, SceneError
from shear_cell.scenes import (
    list_scenes,
    load_scene,
    scene_from_yaml,
    scene_to_yaml,
    validate_scene,
)
from shear_cell.scenes.spec import Scene

SHIPPED = ("paper", "paper_gamma", "sliding", "abbm", "deterministic", "coulomb", "recovery")


def test_shipped_scenes_listed_with_descriptions() -> None:
    scenes = list_scenes()
    assert set(SHIPPED) <= set(scenes)
    assert all(scenes[name].strip() for name in SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenes_load_and_validate(name: str) -> None:
    scene = load_scene(name)
    assert scene.name == name
    assert validate_scene(scene) is scene


def test_scene_parameters_match_the_brief() -> None:
    p = load_scene("paper")
    assert (p.plate.inertia, p.spring.kappa, p.drive.omega) == (0.01, 0.36, 0.005)
    assert (p.friction.law, p.friction.tau0, p.friction.gamma, p.friction.omega0) == ("log", 0.1, 0.01, 0.1)
    assert (p.landscape.law, p.landscape.D, p.landscape.a) == ("ou", 0.001, 1.0)
    g = load_scene("paper_gamma")
    assert (g.landscape.law, g.landscape.shape) == ("gamma", 10.0)
    assert dataclasses.replace(g, name="paper", description=p.description,
                               landscape=p.landscape) == p
    assert load_scene("sliding").drive.omega == 1.0
    a = load_scene("abbm")
    assert (a.plate.inertia, a.friction.law, a.integrator.scheme) == (0.0, "linear", "overdamped")
    # ABBM regime: a << kappa^2 / D, and the Gamma shape c = gamma kappa omega_D / D
    assert a.landscape.a < 0.01 * a.spring.kappa ** 2 / a.landscape.D
    c = a.friction.gamma * a.spring.kappa * a.drive.omega / a.landscape.D
    assert 0 < c < 1  # intermittent
    d = load_scene("deterministic")
    assert d.landscape.law == "none" and d.landscape.D == 0
    c2 = load_scene("coulomb")
    assert c2.friction.law == "coulomb" and c2.friction.static_excess > 0 and c2.landscape.law == "none"
    r = load_scene("recovery")
    assert (r.plate.inertia, r.spring.kappa, r.friction.tau0, r.friction.gamma, r.friction.omega0,
            r.landscape.D, r.landscape.a) == (0.05, 0.99, 0.2, 0.5, 0.01, 4e-4, 2.0)


def test_defaults_come_from_spec(tmp_path) -> None:
    path = tmp_path / "minimal.yaml"
    path.write_text("spring:\n  kappa: 0.5\n")
    scene = load_scene(str(path))
    assert scene == dataclasses.replace(Scene(), name="minimal", spring=dataclasses.replace(Scene().spring, kappa=0.5))


def test_overrides_are_parsed_as_yaml() -> None:
    scene = load_scene("paper", ["spring.kappa=0.5", "integrator.dt=1e-5", "landscape.law=none",
                                 "drive.profile=steps", "drive.times=[10, 20]", "drive.omegas=[0.01, 0.02]"])
    assert scene.spring.kappa == 0.5
    assert scene.integrator.dt == 1e-5  # "1e-5" is a float, not a string
    assert scene.landscape.law == "none"
    assert scene.drive.times == (10.0, 20.0) and scene.drive.omegas == (0.01, 0.02)
    # later overrides win
    assert load_scene("paper", ["spring.kappa=0.5", "spring.kappa=0.7"]).spring.kappa == 0.7


_ = object()  # "value not checked" marker

BAD = [
    # (overrides, key in message, rejected value, fragment of the allowed range)
    (["plate.inertia=-0.1"], "plate.inertia", -0.1, ">= 0"),
    (["spring.kappa=0"], "spring.kappa", 0.0, "> 0"),
    (["spring.kappa=-1"], "spring.kappa", -1.0, "> 0"),
    (["landscape.D=-1e-3"], "landscape.D", -1e-3, ">= 0"),
    (["landscape.a=0"], "landscape.a", 0.0, "> 0"),
    (["landscape.law=gamma", "landscape.shape=0"], "landscape.shape", 0.0, "> 0"),
    (["integrator.dt=0"], "integrator.dt", 0.0, "> 0"),
    (["integrator.dt=-1e-4"], "integrator.dt", -1e-4, "> 0"),
    (["integrator.dt=0.5"], "integrator.dt", 0.5, "<= "),  # > T/4 of the oscillator
    (["encoder.rate=0"], "encoder.rate", 0.0, "> 0"),
    (["encoder.resolution=-3e-5"], "encoder.resolution", -3e-5, ">= 0"),
    (["encoder.jitter=-1"], "encoder.jitter", -1.0, ">= 0"),
    (["output.rate=-5"], "output.rate", -5.0, "> 0"),
    (["friction.law=viscous"], "friction.law", "viscous", "'log', 'linear', 'coulomb'"),
    (["friction.omega0=0"], "friction.omega0", 0.0, "> 0"),
    (["friction.tau0=-0.1"], "friction.tau0", -0.1, ">= 0"),
    (["drive.omega=-0.005"], "drive.omega", -0.005, ">= 0"),
    (["spring.kappa=abc"], "spring.kappa", "abc", "a number"),
    (["spring.kappa=true"], "spring.kappa", True, "a number"),
    (["spring.kappa=.inf"], "spring.kappa", math.inf, "finite"),
    (["integrator.scheme=rk45"], "integrator.scheme", "rk45", "'rk4'"),
    (["spring.kappaa=0.4"], "spring.kappaa", "0.4", "did you mean 'spring.kappa'"),
    (["sprng.kappa=0.4"], "sprng.kappa", "0.4", "did you mean 'spring.kappa'"),
    (["plate.inertia=0"], "friction.law", "log", "'linear'"),
    (["drive.profile=steps"], "drive.times", (), "breakpoint"),
    (["drive.profile=steps", "drive.times=[1, 2]", "drive.omegas=[1]"], "drive.omegas", (1.0,), "as many"),
    (["drive.profile=ramps", "drive.times=[2, 1]", "drive.omegas=[1, 1]"], "drive.times[1]", 1.0, "increasing"),
    (["drive.times=[1, -2]"], "drive.times[1]", -2.0, ">= 0"),
    (["friction.static_excess=0.1"], "friction.static_excess", 0.1, "coulomb"),
    (["integrator.scheme=overdamped"], "integrator.scheme", "overdamped", "plate.inertia = 0"),
    (["spring.kappa"], "--set", "spring.kappa", "section.key=value"),
]


@pytest.mark.parametrize(("overrides", "key", "value", "allowed"), BAD)
def test_bad_values_name_key_value_and_range(overrides: list[str], key: str, value: object,
                                             allowed: str) -> None:
    with pytest.raises(ParameterError) as info:
        load_scene("paper", overrides)
    err = info.value
    assert err.key == key
    assert err.value == value and type(err.value) is type(value)
    assert allowed in err.allowed
    assert f"{key}={value!r}" in str(err) and allowed in str(err)


def test_abbm_overrides_are_consistent() -> None:
    scene = load_scene("paper", ["plate.inertia=0", "friction.law=linear", "integrator.scheme=overdamped",
                                 "integrator.dt=1e-3"])
    assert scene.plate.inertia == 0.0


def test_unknown_section_in_file_suggests(tmp_path) -> None:
    path = tmp_path / "typo.yaml"
    path.write_text("sprin:\n  kappa: 0.5\n")
    with pytest.raises(ParameterError, match=r"did you mean 'spring'"):
        load_scene(str(path))
    path.write_text("friction:\n  tau_0: 0.5\n")
    with pytest.raises(ParameterError, match=r"did you mean 'friction\.tau0'"):
        load_scene(str(path))


def test_unknown_scene_and_bad_yaml(tmp_path) -> None:
    with pytest.raises(SceneError, match=r"did you mean 'paper'"):
        load_scene("papr")
    with pytest.raises(SceneError, match=r"does not exist"):
        load_scene(str(tmp_path / "missing.yaml"))
    bad = tmp_path / "bad.yaml"
    bad.write_text("spring: [unclosed\n")
    with pytest.raises(SceneError, match=r"invalid YAML"):
        load_scene(str(bad))


def test_validate_scene_rechecks_hand_built_scenes() -> None:
    scene = Scene(spring=dataclasses.replace(Scene().spring, kappa=-1.0))
    with pytest.raises(ParameterError, match=r"spring\.kappa"):
        validate_scene(scene)


def _dt_limit(scene: Scene) -> float:
    """The model's dt bound when the model package exists, else T/4."""
    try:
        from shear_cell.plate.simulator import max_dt
    except ImportError:
        return 2 * math.pi * math.sqrt(scene.plate.inertia / scene.spring.kappa) / 4
    return max_dt(scene)


@pytest.mark.parametrize("name", ["paper", "recovery", "abbm"])
def test_dt_limit_checked_before_any_work(name: str) -> None:
    limit = _dt_limit(load_scene(name))
    assert load_scene(name, [f"integrator.dt={0.99 * limit!r}"]).integrator.dt == 0.99 * limit
    with pytest.raises(ParameterError) as info:
        load_scene(name, [f"integrator.dt={1.01 * limit!r}"])
    assert info.value.key == "integrator.dt" and info.value.value == 1.01 * limit


@pytest.mark.parametrize("name", SHIPPED)
def test_yaml_round_trip_is_exact(name: str) -> None:
    scene = load_scene(name, ["spring.kappa=0.1234567890123456789", "encoder.jitter=1.1e-17"])
    for seed in (None, 0, 2**40 + 7):
        text = scene_to_yaml(scene, seed)
        back, back_seed = scene_from_yaml(text)
        assert back == scene and back_seed == seed
        assert scene_to_yaml(back, back_seed) == text


def test_round_trip_with_awkward_strings() -> None:
    scene = dataclasses.replace(load_scene("paper"), name="x: y", description='multi\nline "quoted" # not a comment')
    back, _ = scene_from_yaml(scene_to_yaml(scene, 1))
    assert back == scene


def test_scene_yaml_seed_validation() -> None:
    text = scene_to_yaml(load_scene("paper"), 3).replace("seed: 3", "seed: -3")
    with pytest.raises(ParameterError, match=r"seed"):
        scene_from_yaml(text)


def test_duplicate_keys_are_an_error_naming_key_and_lines(tmp_path) -> None:
    path = tmp_path / "dup.yaml"
    path.write_text("spring:\n  kappa: 0.5\nplate:\n  inertia: 0.02\nspring:\n  kappa: 0.7\n")
    with pytest.raises(SceneError, match=r"duplicate key 'spring' on line 5 \(first given on line 1\)"):
        load_scene(str(path))
    path.write_text("friction:\n  tau0: 0.1\n  gamma: 0.01\n  tau0: 0.2\n")
    with pytest.raises(SceneError, match=r"dup.yaml: duplicate key 'tau0' on line 4 \(first given on line 2\)"):
        load_scene(str(path))
    with pytest.raises(SceneError, match=r"duplicate key 'seed'"):
        scene_from_yaml("seed: 1\nseed: 2\n")


def test_unreadable_scene_files_are_scene_errors(tmp_path) -> None:
    path = tmp_path / "latin1.yaml"
    path.write_bytes("description: caf\u00e9\n".encode("latin-1"))
    with pytest.raises(SceneError, match=r"latin1.yaml: not a UTF-8 text file \(byte 16"):
        load_scene(str(path))
    folder = tmp_path / "dir.yaml"
    folder.mkdir()
    with pytest.raises(SceneError, match=r"dir\.yaml"):
        load_scene(str(folder))


@pytest.mark.parametrize("key", ["output.rate", "encoder.rate"])
def test_rates_bounded_before_any_allocation(key: str) -> None:
    with pytest.raises(ParameterError) as info:
        load_scene("paper", [f"{key}=1e9"])
    assert info.value.key == key and info.value.value == 1e9 and "<= 100000 (Hz)" in info.value.allowed
    assert getattr(load_scene("paper", [f"{key}=1e5"]), key.split(".")[0]).rate == 1e5


@pytest.mark.parametrize("name", ["paper", "recovery", "abbm"])
def test_printed_dt_limit_is_accepted(name: str) -> None:
    limit = _dt_limit(load_scene(name))
    with pytest.raises(ParameterError) as info:
        load_scene(name, [f"integrator.dt={limit * (1 + 1e-12)!r}"])
    printed = info.value.allowed.split("<= ")[1].split(" ")[0]
    assert float(printed) <= limit and float(printed) == pytest.approx(limit, rel=1e-5)
    assert load_scene(name, [f"integrator.dt={printed}"]).integrator.dt == float(printed)


def test_printable_at_most_never_exceeds() -> None:
    import random

    from shear_cell.scenes.schema import printable_at_most

    rng = random.Random(3)
    for _ in range(2000):
        x = 10 ** rng.uniform(-12, 6)
        text = printable_at_most(x)
        assert float(text) <= x and float(text) >= x * (1 - 1e-5)
    assert printable_at_most(0.05235987755982989) == "0.0523598"


def test_scene_seed_uses_the_one_seed_range() -> None:
    text = scene_to_yaml(load_scene("paper"), 2**63 - 1)
    assert scene_from_yaml(text)[1] == 2**63 - 1
    with pytest.raises(ParameterError, match=r"seed=9223372036854775808 .*2\*\*63 - 1"):
        scene_from_yaml(text.replace(f"seed: {2**63 - 1}", f"seed: {2**63}"))


def test_landscape_against_friction_warnings() -> None:
    from scipy import stats

    from shear_cell.scenes import scene_warnings
    from shear_cell.scenes.physics_checks import negative_torque_fraction

    for name in SHIPPED:  # no shipped scene asks for a negative reaction torque
        assert scene_warnings(load_scene(name)) == [], name
    # the case: sqrt(D/a) >> tau0, the plate ran ahead of the motor
    strong = load_scene("paper", ["landscape.D=0.05", "landscape.a=0.5"])
    (text,) = scene_warnings(strong)
    floor = 0.1 - (2 * math.log(2) - 1) * 0.01 * 0.1
    p = stats.norm.cdf(-floor / math.sqrt(0.05 / 0.5))
    assert negative_torque_fraction(strong) == pytest.approx(p, rel=1e-9)
    assert "sqrt(D/a) = 0.316 N m" in text and f"about {100 * p:.2g} %" in text and "landscape.D = 0.05" in text
    # the gamma law is bounded below by -sqrt(shape D/a): compare with scipy's Gamma CDF
    g = load_scene("paper_gamma", ["landscape.D=0.01", "landscape.shape=2"])
    theta = math.sqrt(0.01 / 2)
    assert negative_torque_fraction(g) == pytest.approx(stats.gamma(2).cdf(2 - floor / theta), rel=1e-9)
    # paper_gamma: tau_s >= -0.1 N m, just below -0.0996: a vanishing tail
    assert 0.0 < negative_torque_fraction(load_scene("paper_gamma")) < 1e-15
    assert negative_torque_fraction(load_scene("paper_gamma", ["friction.tau0=0.11"])) == 0.0
