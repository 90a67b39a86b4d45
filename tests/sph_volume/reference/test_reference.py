import numpy as np
import pytest

from sph_volume.errors import ParticleDataError
from sph_volume.kernels import get_kernel
from sph_volume.neighbours import sph_sum
from sph_volume.particles import Particles
from sph_volume.transfer import TransferFunction, corrected_opacity


def brute_force(centres, h, weights, points, kernel):
    d = np.linalg.norm(points[:, None, :] - centres[None, :, :], axis=2)
    return (kernel(d, h[None, :]) * weights[None, :]).sum(axis=1)


@pytest.mark.parametrize("spread", [0.0, 3.0, 9.0])  # h over 0, 3 and 9 e-folds
def test_neighbour_sum_equals_brute_force(spread):
    rng = np.random.default_rng(7)
    n = 3000
    pos = rng.normal(size=(n, 3)) * 2 + 1e6  # far from the origin on purpose
    h = 0.2 * np.exp(spread * rng.uniform(-0.5, 0.5, n))
    w = rng.uniform(0.5, 2, n)
    pts = rng.normal(size=(1500, 3)) * 2 + 1e6
    k = get_kernel("cubic_spline")
    got = sph_sum(pos, h, w, pts, k)
    expect = brute_force(pos, h, w, pts, k)
    assert np.max(np.abs(got - expect)) <= 1e-12 * np.abs(expect).max()


def test_coincident_particles_and_empty_inputs():
    k = get_kernel("wendland_c2")
    pos = np.zeros((5, 3))
    got = sph_sum(pos, np.ones(5), np.ones(5), np.zeros((1, 3)), k)
    assert np.isclose(got[0], 5 * k(0.0, 1.0))
    assert sph_sum(np.zeros((0, 3)), np.ones(0), np.ones(0), np.zeros((2, 3)), k).tolist() == [0, 0]


def make(n=4, **over):
    kw = dict(positions=np.zeros((n, 3)), smoothing_length=np.ones(n), mass=np.ones(n),
              density=np.ones(n))
    kw.update(over)
    return Particles(**kw, source="demo.h5")


@pytest.mark.parametrize("field,value,rule", [
    ("smoothing_length", -1.0, "> 0"), ("smoothing_length", 0.0, "> 0"),
    ("density", 0.0, "> 0"), ("mass", -2.0, ">= 0"), ("density", np.nan, "non-finite"),
])
def test_validation_names_field_index_and_value(field, value, rule):
    arr = np.ones(4)
    arr[2] = value
    with pytest.raises(ParticleDataError) as e:
        make(**{field: arr})
    assert e.value.field == field and e.value.index == 2
    assert "demo.h5" in str(e.value) and field in str(e.value) and rule in str(e.value)


def test_validation_catches_nan_positions_and_fields():
    pos = np.zeros((4, 3))
    pos[3, 1] = np.inf
    with pytest.raises(ParticleDataError, match="positions.*index 3"):
        make(positions=pos)
    with pytest.raises(ParticleDataError, match="'u'.*index 1"):
        make(fields={"u": [0, np.nan, 0, 0]})
    with pytest.raises(ParticleDataError, match="shape"):
        make(mass=np.ones(3))


def test_transfer_function_scaling_and_lookup():
    lut = np.array([[0, 0, 0, 0], [1, 0.5, 0, 1]], float)
    tf = TransferFunction(lut, 1e-10, 1e10, "log")
    assert np.allclose(tf.normalise([1e-10, 1.0, 1e10, 1e20, 0.0, -1.0]), [0, .5, 1, 1, 0, 0])
    assert np.allclose(tf.lookup(0.25), [0.25, 0.125, 0, 0.25])
    tf_lin = TransferFunction(lut, -1.0, 1.0, "linear")
    assert np.allclose(tf_lin.normalise([-2, 0, 0.5]), [0, 0.5, 0.75])
    with pytest.raises(ValueError):
        TransferFunction(lut, 0.0, 1.0, "log")


def test_opacity_correction_composes():
    # two half steps must absorb exactly what one full step does
    a = np.array([0.0, 0.3, 0.9, 1.0])
    one = corrected_opacity(a, 1.0, 1.0)
    half = corrected_opacity(a, 0.5, 1.0)
    assert np.allclose(1 - (1 - half) ** 2, one) and np.allclose(one, a)


def test_hash_collisions_never_double_count(monkeypatch):
    import sph_volume.neighbours as nb
    # a hash that sends cells with equal ix+iy+iz to one key: collisions everywhere
    monkeypatch.setattr(nb, "_P", np.ones(3, dtype=np.int64))
    rng = np.random.default_rng(2)
    pos = rng.uniform(0, 3, (800, 3))
    h = rng.uniform(0.1, 0.3, 800)
    pts = rng.uniform(0, 3, (400, 3))
    k = get_kernel("cubic_spline")
    got = nb.sph_sum(pos, h, np.ones(800), pts, k)
    assert np.allclose(got, brute_force(pos, h, np.ones(800), pts, k), rtol=1e-12, atol=0)
