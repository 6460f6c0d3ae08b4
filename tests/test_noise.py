"""[noise]: schema, seeded reproducibility, and what the MuJoCo plant really applies."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from conftest import MINIMAL

from formation_mj.cli import main
from formation_mj.scenario import ScenarioError, load_scenario
from formation_mj.sensing.sensors import PoseFixes
from formation_mj.simulation import prepare
from formation_mj.world.plants import make_plant
from formation_mj.world.scene import PhysicalVariation

NOISY = MINIMAL + """
[noise]
position_std = 0.002
heading_std = 0.005
wheel_speed_std = 0.2
friction = [1.5, 2.5]
payload_mass = [0.0, 1.0]

[noise.follower1]
payload_mass = 0.75
"""


@pytest.mark.parametrize(("extra", "key", "words"), [
    ("[noise]\nposition_sd = 0.1\n", "noise.position_sd", "unknown key"),
    ("[noise]\nposition_std = -0.1\n", "noise.position_std", "must be >= 0"),
    ("[noise]\nfriction = [2.0, 1.0]\n", "noise.friction", "lo <= hi"),
    ("[noise]\npayload_mass = [-1.0, 1.0]\n", "noise.payload_mass", "lo <= hi"),
    ("[noise.follower9]\nfriction = 1.0\n", "noise.follower9", "unknown key or robot"),
    ("[noise.leader]\nfriction = 0\n", "noise.leader.friction", "must be > 0"),
])
def test_bad_noise_keys(write_scenario, extra, key, words):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write_scenario(MINIMAL + extra))
    assert info.value.key == key and words in info.value.problem


def test_physical_variation_is_in_the_compiled_model(write_scenario):
    prep = prepare(load_scenario(write_scenario(NOISY)))
    v = prep.variation
    assert v is not None
    assert np.all((1.5 <= v.wheel_friction) & (v.wheel_friction <= 2.5))
    assert v.payload_mass[1] == 0.75  # the per-robot override
    assert 0.0 <= v.payload_mass[0] <= 1.0
    m = prep.plant.model
    for i, name in enumerate(("leader", "follower1")):
        for side in ("left", "right"):
            assert m.geom_friction[m.geom(f"{name}/{side}_wheel").id, 0] == v.wheel_friction[i]
        # chassis 2 kg in the MJCF, plus the payload
        assert m.body_mass[m.body(f"{name}/base").id] == pytest.approx(2.0 + v.payload_mass[i])
    # the same seed draws the same values; another seed others
    again = prepare(load_scenario(write_scenario(NOISY))).variation
    np.testing.assert_array_equal(again.wheel_friction, v.wheel_friction)
    other = prepare(load_scenario(write_scenario(NOISY), overrides={"seed": 1})).variation
    assert not np.array_equal(other.wheel_friction, v.wheel_friction)


def test_kinematic_plant_ignores_physical_variation(write_scenario):
    prep = prepare(load_scenario(write_scenario(NOISY), plant="kinematic"))
    assert prep.variation is None


def test_measurement_noise_statistics():
    """A fix every step: truth + N(0, σ²) per component, heading wrapped."""
    rng = np.random.default_rng(0)
    fixes = PoseFixes(20000, 1, 0, 0.01, 0.02)
    fixes.sample(0, np.zeros((20000, 3)), rng)
    err = fixes.deliver(0)[0].z
    np.testing.assert_allclose(err.std(axis=0), [0.01, 0.01, 0.02], rtol=0.03)
    np.testing.assert_allclose(err.mean(axis=0), 0.0, atol=1e-3)


def test_actuation_noise_statistics(write_scenario):
    from formation_mj.sensing.layer import Sensing
    from formation_mj.simulation.prepare import streams

    sc = load_scenario(write_scenario(NOISY))
    prep = prepare(sc)
    rngs = streams(0)
    layer = Sensing(sc, prep.geometry, prep.plant.poses(), rngs[1], rngs[3])
    cmd = np.stack([layer.actuate(np.full((2, 2), 10.0)) for _ in range(5000)])
    assert cmd.std() == pytest.approx(sc.noise.wheel_speed_std, rel=0.03)


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_same_seed_same_bytes_other_seed_other_run(write_scenario, tmp_path):
    path = write_scenario(NOISY)
    outs = []
    for i, seed in enumerate((4, 4, 5)):
        out = tmp_path / f"r{i}"
        assert main(["run", str(path), "--out", str(out), "--duration", "2", "--seed",
                     str(seed), "--no-rrd", "--no-mcap", "--no-figures"]) == 0
        outs.append(_sha(out / "timeseries.parquet"))
    assert outs[0] == outs[1] and outs[0] != outs[2]


def test_zero_noise_table_is_the_noise_free_run(write_scenario, tmp_path):
    zero = MINIMAL + "[noise]\nposition_std = 0.0\npayload_mass = 0.0\n"
    shas = []
    for i, text in enumerate((MINIMAL, zero)):
        out = tmp_path / f"z{i}"
        assert main(["run", str(write_scenario(text, f"s{i}.toml")), "--out", str(out),
                     "--duration", "2", "--no-rrd", "--no-mcap", "--no-figures"]) == 0
        shas.append(_sha(out / "timeseries.parquet"))
    assert shas[0] == shas[1]


@pytest.mark.parametrize("mu", [0.3, 2.0])
def test_friction_limits_the_acceleration(mu):
    # From rest, both wheels commanded 27 rad/s for 0.2 s. Coulomb friction
    # bounds the acceleration by mu*g, so the distance by mu*g*t^2/2
    # (0.059 m at mu = 0.3); with mu = 2 the motors (not the floor) limit it
    # and the robot covers more than the mu = 0.3 bound. MuJoCo's soft contact
    # lets the low-friction robot exceed the rigid Coulomb bound by ~1 %
    # (measured 0.0594 m against 0.0589 m), hence the 2 % tolerance.
    plant = make_plant("mujoco", ["solo"], np.zeros((1, 3)), np.array([27.0]),
                       np.zeros((0, 2)), np.zeros(0), 0.002, 0.01,
                       variation=PhysicalVariation(np.array([mu]), np.array([0.0])))
    for _ in range(20):
        plant.step(np.array([[27.0, 27.0]]))
    x = plant.poses()[0, 0]
    g = -plant.model.opt.gravity[2]
    bound = 0.5 * 0.3 * g * 0.2**2
    if mu == 0.3:
        assert x <= bound * 1.02
    else:
        assert x > bound * 1.2
