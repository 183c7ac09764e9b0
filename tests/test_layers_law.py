"""Each internal layer its own loading law (issue 25, item 2): the old law by default, a stiff layer's
peak where its own curve puts it, every engine alike, and derivatives through it."""

import json
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SHORT

from axial_jax.cli import main as cli
from axial_jax.data.reference import Reference
from axial_jax.data.signals import signals_from_command
from axial_jax.engines.native import NativeEngine
from axial_jax.errors import InputError
from axial_jax.identification import driver as identification
from axial_jax.identification.config import IdentifyConfig
from axial_jax.model import drive, interaction, parameters
from axial_jax.model.fitness import Objective
from axial_jax.model.friction import Friction
from axial_jax.model.tissue import Layer, Tissue
from axial_jax.optim import pso

DT = 1e-3
RADIUS = 0.635e-3


def _stack(*tissues, fric=Friction()):
    """Params of several tissues as one batch, float64 on the host."""
    each = [interaction.make_params(t, fric) for t in tissues]
    return interaction.Params(*(np.stack([np.asarray(p[i], np.float64) for p in each])
                                for i in range(len(interaction.Params._fields))))


def _path(*stops_mm, step_mm=0.01):
    """Tip depths (m) from 1 mm before contact through each stop in turn, at about step_mm per step."""
    here, out = -1.0, []
    for stop in stops_mm:
        n = int(round(abs(stop - here) / step_mm))
        out.append(np.linspace(here, stop, n + 1)[1:])
        here = stop
    return np.concatenate(out) * 1e-3


def _old_step(p, s, depth, xp):
    """The former interaction.step's tip element, where every layer loads along the tip's law."""
    ruptured, u, previous, layer = s
    count = p.layer_depth.shape[-1]
    hit = xp.arange(count) == layer[..., None]
    none = layer >= count
    layer_depth = xp.sum(xp.where(hit, p.layer_depth, 0.0), axis=-1) + xp.where(none, xp.inf, 0.0)
    none_force = xp.where(none, interaction.NO_LAYER_FORCE, 0.0)
    layer_force = xp.sum(xp.where(hit, p.layer_force, 0.0), axis=-1) + none_force
    compression = lambda force: interaction.tip_compression(force, p.tip_stiffness, p.tip_stiffening, xp)
    u_layer = xp.minimum(compression(layer_force),
                         compression(p.cutting_force) + xp.maximum(depth - layer_depth, 0.0))
    u_yield = xp.where(ruptured, u_layer, compression(p.puncture_force))
    u = xp.clip(u + (depth - previous), 0.0, xp.minimum(u_yield, xp.maximum(depth, 0.0)))
    f_tip = interaction.tip_force(u, p.tip_stiffness, p.tip_stiffening, xp)
    broke = ruptured & (depth >= layer_depth) & (f_tip >= layer_force * (1 - 1e-6))
    ruptured = ruptured | (f_tip >= p.puncture_force * (1 - 1e-6))
    return (ruptured, u, depth, layer + broke.astype(layer.dtype)), f_tip


def _new_step(p, s, depth, xp):
    s, _ = interaction.step(p, s, depth, (depth - s.depth) / DT, 0.0 * depth, RADIUS, DT, xp)
    return s, interaction.tip_force(s.compression, s.law_stiffness, s.law_stiffening, xp, p.tip_quadratic)


def _tip_forces(step, p, s, depths, xp=np):
    out = []
    for depth in depths:
        s, f = step(p, s, xp.full(p.k.shape, depth, p.k.dtype), xp)
        out.append(f)
    return np.stack(out, axis=-1)


def _layered(tip_law, own=None):
    """Three layers, the second with its own law (``own``: (stiffness, stiffening)) or none."""
    second = Layer(7.0, 1.5) if own is None else Layer(7.0, 1.5, *own)
    return Tissue(tip_stiffness_N_per_mm=1.0, tip_law=tip_law,
                  layers=(Layer(4.0, 0.8), second, Layer(12.0, 1.2)))


@pytest.mark.parametrize("xp", [np, jnp], ids=["numpy float64", "jax float32"])
def test_a_layer_on_the_tips_law_is_the_old_law_bit_for_bit(xp):
    """In, a retreat and a hold after the second layer, in again through the third: the same tip
    force at every step as before layers had laws of their own, with or without the tip's law given."""
    p = _stack(_layered("linear"), _layered("linear", (1.0, 0.3)), _layered("exponential"),
               _layered("exponential", (1.0, 0.2)),
               Tissue(tip_law="exponential", layers=(Layer(3.0, 2.0), Layer(5.0, 2.5), Layer(6.0, 3.0))))
    depths = _path(9.0, 8.4, 8.4, 14.0, step_mm=0.02)
    n = p.k.shape[0]
    if xp is jnp:
        p = interaction.Params(*(jnp.asarray(v, jnp.float32) for v in p))
        old_step, new_step = (jax.jit(step, static_argnums=3) for step in (_old_step, _new_step))
        new_state = jax.vmap(lambda _: interaction.init())(jnp.arange(n))
    else:
        old_step, new_step = _old_step, _new_step
        zero = np.zeros(n)
        new_state = interaction.State(np.zeros(n, bool), zero, np.zeros((n, 2)), zero, np.zeros(n, np.int32),
                                      zero, zero)
    old_state = (new_state.ruptured, new_state.compression, new_state.depth, new_state.layer)
    want = _tip_forces(old_step, p, old_state, depths, xp)
    got = _tip_forces(new_step, p, new_state, depths, xp)
    assert np.array_equal(got, want)
    assert np.all(want[:4].max(axis=-1) > 1.49)  # each punctured and met its layers
    stiff = _stack(_layered("linear", (3.0, 0.3)))
    zero = np.zeros(1)
    state = interaction.State(np.zeros(1, bool), zero, np.zeros((1, 2)), zero, np.zeros(1, np.int32), zero, zero)
    assert not np.array_equal(_tip_forces(_new_step, stiff, state, depths), want[:1])


def test_layers_take_their_own_law_and_refuse_a_bad_one():
    t = Tissue(tip_law="exponential", layers=[{"depth_mm": 5.0, "force_N": 1.2, "stiffness_N_per_mm": 3.0,
                                                "stiffening_per_mm": 0.4}, {"depth_mm": 8.0, "force_N": 2.0}])
    assert t.layers == (Layer(5.0, 1.2, 3.0, 0.4), Layer(8.0, 2.0))
    p = interaction.make_params(t, Friction())
    np.testing.assert_allclose(p.layer_stiffness, [3000.0, 0.0])  # 0: the tip's
    np.testing.assert_allclose(p.layer_stiffening, [400.0, 0.0])
    linear = interaction.make_params(Tissue(layers=(Layer(5.0, 1.2, 3.0, 0.4),)), Friction())
    np.testing.assert_allclose(linear.layer_stiffening, [0.0])  # the linear law has no stiffening
    for layers, message in [
        ([{"depth_mm": 5.0, "force_N": 1.2, "stiffness": 3.0}], "may have stiffness_N_per_mm"),
        ([{"depth_mm": 5.0, "stiffness_N_per_mm": 3.0}], "needs depth_mm and force_N"),
        ([{"depth_mm": 5.0, "force_N": 1.2, "stiffness_N_per_mm": -3.0}], "layer stiffness_N_per_mm must be"),
        ([Layer(5.0, 1.2)], None),
    ]:
        if message is None:
            Tissue(layers=layers)
            continue
        with pytest.raises(InputError, match=message) as info:
            Tissue(layers=layers)
        assert "\n" not in str(info.value)
    with pytest.raises(InputError, match="layer stiffening_per_mm must be a finite number"):
        Layer(5.0, 1.2, stiffening_per_mm=float("nan"))


def test_a_tip_held_inside_a_layer_holds_its_force_and_unloads_along_the_layers_law():
    """Linear law, 1 N/mm tip, a 3 N/mm layer at 7 mm (cutting 0.5 N): at 7.5 mm the tip force is
    0.5 + 3·0.5 = 2 N; held there it stays; backed off to 7.4 mm it is 2 − 3·0.1 N; backed off past the
    layer's depth to 6.9 mm, 0.5 − 1·0.1 N (along the tip's law from the layer's depth)."""
    p = _stack(Tissue(tip_stiffness_N_per_mm=1.0, layers=(Layer(7.0, 5.0, 3.0),)))
    into, hold, back = _path(7.5), np.full(50, 7.5e-3), np.linspace(7.5, 6.9, 61)[1:] * 1e-3
    zero = np.zeros(1)
    state = interaction.State(np.zeros(1, bool), zero, np.zeros((1, 2)), zero, np.zeros(1, np.int32), zero, zero)
    f = _tip_forces(_new_step, p, state, np.concatenate([into, hold, back]))[0]
    n = len(into) + len(hold)
    np.testing.assert_allclose(f[len(into) - 1:n], 2.0, atol=1e-5)
    np.testing.assert_allclose(f[n + 9], 2.0 - 0.3, atol=1e-5)
    np.testing.assert_allclose(f[-1], 0.5 - 0.1, atol=1e-5)


@pytest.fixture(scope="module")
def command(scene):
    return signals_from_command(drive.command(SHORT, scene.gap_mm, scene.dt))


def test_a_stiff_layer_after_a_soft_capsule_peaks_at_its_force_over_its_own_travel(reduced, scene, command):
    """Soft capsule (0.3 N/mm), stiff layer (3 N/mm) at 5 mm rupturing at 2 N, cutting at 0.3 N, no friction:
    past the layer's depth the tip force climbs from 0.3 N at 3 N/mm and peaks at 2 N after
    (2 − 0.3)/3 = 0.567 mm; on the tip's law it would need 5.67 mm and never get there."""
    tissue = lambda k: Tissue(tip_stiffness_N_per_mm=0.3, puncture_force_N=1.0, cutting_force_N=0.3,
                              layers=(Layer(5.0, 2.0, k),))
    p = _stack(tissue(3.0), tissue(None), fric=Friction(coulomb_N_per_mm=1e-6, static_N_per_mm=1e-6,
                                                       viscous_Ns_per_mm2=0.0))
    tr = reduced.traces(p, command, prescribed=True)
    depth = tr.x_mm - scene.gap_mm - tr.deformation_mm
    step_mm = np.max(np.diff(depth[0]))
    for i, k_layer in ((0, 3.0), (1, 0.3)):
        after = np.arange(depth.shape[1]) > np.argmax(tr.ruptured[i])
        inside = after & (depth[i] > 5.0)
        peak = np.argmax(np.where(inside, tr.force_N[i], -np.inf))
        entry = np.argmax(inside)
        assert tr.force_N[i, entry - 1] == pytest.approx(0.3, abs=1e-3)
        travel = depth[i, peak] - 5.0
        if k_layer == 3.0:
            assert tr.force_N[i, peak] == pytest.approx(2.0, abs=1e-3)
            assert tr.force_N[i, peak + 1] == pytest.approx(0.3, abs=1e-3)  # ruptured: back to cutting
            assert abs(travel - (2.0 - 0.3) / 3.0) <= 2 * step_mm
        else:
            assert tr.force_N[i, peak] < 1.8 and travel > 4.0  # still loading at the deepest point
        rising = inside & (np.arange(depth.shape[1]) <= peak) & (np.arange(depth.shape[1]) > entry)
        slope = np.polyfit(depth[i, rising], tr.force_N[i, rising], 1)[0]
        assert slope == pytest.approx(k_layer, rel=0.02)


def _own_law_layers(*more):
    return _stack(Tissue(cutting_force_N=0.25, tip_law="exponential", layers=(Layer(5.0, 1.6, 1.5, 0.6),)),
                  Tissue(cutting_force_N=0.25, tip_law="quadratic", layers=(Layer(4.0, 1.2, 12.0),)), *more)


@pytest.mark.parametrize("tip_law", ["linear", "exponential", "quadratic"])
def test_a_layer_given_by_its_rupture_depth_ruptures_there_as_its_stiffness_would(tip_law):
    """A layer at 5 mm rupturing at 2 N given by its rupture depth 5.6 mm: the stiffness that sets is the one
    whose curve from the cutting level (0.3 N) reaches 2 N over 0.6 mm (for the linear law 1.7/0.6 N/mm); the
    same tip force at every step as the layer given by that stiffness, and the drop at 5.6 mm."""
    curve = {"linear": None, "exponential": 0.8, "quadratic": 1.5}[tip_law]
    by_depth = Tissue(tip_stiffness_N_per_mm=0.5, puncture_force_N=1.0, cutting_force_N=0.3, tip_law=tip_law,
                      tip_stiffening_per_mm=0.1, layers=(Layer(5.0, 2.0, stiffening_per_mm=curve, rupture_mm=5.6),))
    b = 0.0 if curve is None else curve * 1e3
    k = float(interaction.layer_stiffness(0.6e-3, 2.0, 0.3, b, np, float(tip_law == "quadratic")))
    reach = lambda f: interaction.tip_compression(f, k, b, np, float(tip_law == "quadratic"))
    assert reach(2.0) - reach(0.3) == pytest.approx(0.6e-3, rel=1e-9)
    if tip_law == "linear":
        assert k == pytest.approx(1.7 / 0.6e-3, rel=1e-12)
    by_stiffness = replace(by_depth, layers=(Layer(5.0, 2.0, k / 1e3, curve),))
    p = _stack(by_depth, by_stiffness)
    np.testing.assert_allclose(p.layer_rupture, [[5.6e-3], [0.0]], rtol=1e-7)  # made in float32
    depths = _path(8.0, step_mm=0.001)
    zero = np.zeros(2)
    state = interaction.State(np.zeros(2, bool), zero, np.zeros((2, 2)), zero, np.zeros(2, np.int32), zero, zero)
    f = _tip_forces(_new_step, p, state, depths)
    np.testing.assert_allclose(f[0], f[1], rtol=0, atol=1e-6)
    peak = np.argmax(np.where(depths > 5.0e-3, f[0], 0.0))
    assert f[0, peak] == pytest.approx(2.0, abs=1e-3) and depths[peak] == pytest.approx(5.6e-3, abs=2e-6)
    assert f[0, peak + 1] == pytest.approx(0.3, abs=1e-6)


def test_a_rupture_depth_no_curve_reaches_gives_the_softest_layer_and_finite_values():
    """An exponential law too curved to climb from 0.3 to 2 N over 6 mm (0.3·e^(1/mm·6 mm) > 2 N) gets the least
    stiffness; a rupture at (or above) the layer's depth, or a layer weaker than cutting, stays finite."""
    soft = interaction.layer_stiffness(6e-3, 2.0, 0.3, 1e3, np)
    assert soft == interaction.LAYER_STIFFNESS_MIN
    for span, force in ((0.0, 2.0), (-1e-3, 2.0), (1e-3, 0.2)):
        for law in (0.0, 1.0):
            k = interaction.layer_stiffness(span, force, 0.3, 500.0, np, law)
            assert np.isfinite(k) and k >= interaction.LAYER_STIFFNESS_MIN
    with pytest.raises(InputError, match="stiffness_N_per_mm or rupture_mm"):
        Layer(5.0, 2.0, 3.0, rupture_mm=6.0)
    with pytest.raises(InputError, match="rupture_mm 4 must not lie above its depth_mm 5"):
        Layer(5.0, 2.0, rupture_mm=4.0)


def test_native_and_reduced_agree_on_layers_of_their_own_law(reduced, scene, scene_config, command):
    """The NumPy interaction on native MuJoCo (float64) against the reduced engine (float32), to the
    tolerance of tests/test_native.py; the reduced engine against MJX: tests/test_reduced.py, "own law"."""
    p = _own_law_layers(Tissue(cutting_force_N=0.25, tip_law="exponential", layers=(Layer(4.5, 1.4, rupture_mm=5.1),)))
    want = reduced.traces(p, command, prescribed=True)
    native = NativeEngine(scene, scene_config.drive, nthread=2).traces(p, command, prescribed=True)
    assert np.array_equal(native.ruptured, want.ruptured)
    np.testing.assert_allclose(native.force_N, want.force_N, rtol=0, atol=5e-3)
    np.testing.assert_allclose(native.deformation_mm, want.deformation_mm, rtol=0, atol=1e-4)
    # each layer's rupture drops the tip force from its own rupture force to the cutting force
    for i, force in enumerate((1.6, 1.2, 1.4)):
        after = np.arange(len(command.t) - 1) > np.argmax(want.ruptured[i]) + 1
        drop = np.max(np.where(after, -np.diff(want.force_N[i]), 0.0))
        assert drop == pytest.approx(force - 0.25, abs=0.02)


@jax.jit
def _law_sum(p, depths):
    """The tip forces summed along a depth path: a smooth function of the params."""
    def body(s, depth):
        s, f = _new_step(p, s, depth, jnp)
        return s, f
    return jnp.sum(jax.lax.scan(body, interaction.init(p.k.dtype), depths)[1])


_law_gradient = jax.jit(jax.grad(_law_sum))


@pytest.mark.parametrize("given", ["stiffness", "rupture depth"])
@pytest.mark.parametrize("tip_law", ["linear", "exponential", "quadratic"])
def test_derivatives_through_a_layers_own_law_are_finite_and_match_finite_differences(tip_law, given):
    """Into a layer of its own law (loading it, not rupturing it), back out past its depth, in again;
    finite on a path that steps on the layer's depth exactly, and b = 0 under the linear law. A layer given
    by its rupture depth (9 mm, beyond the path) has derivatives in it and in its force, through its stiffness."""
    with jax.enable_x64():
        layer = Layer(7.0, 5.0, 3.0, 0.5) if given == "stiffness" else Layer(7.0, 5.0, None, 0.5, rupture_mm=9.0)
        t = Tissue(tip_stiffness_N_per_mm=1.0, tip_law=tip_law, layers=(layer,))
        p = interaction.Params(*(jnp.asarray(v, jnp.float64)[0] for v in _stack(t)))
        d = float(p.layer_depth[0])
        depths = _path(7.405, 6.805, 7.505)
        assert np.min(np.abs(depths - d)) > 1e-7
        tie = depths.copy()
        tie[np.argmin(np.abs(depths - d))] = d
        assert all(np.all(np.isfinite(g)) for g in _law_gradient(p, tie))
        grads = _law_gradient(p, depths)
        assert all(np.all(np.isfinite(g)) for g in grads)
        law = ["layer_stiffness"] if given == "stiffness" else ["layer_rupture", "layer_force", "cutting_force"]
        names = law + ["layer_depth"] + (["layer_stiffening"] if tip_law != "linear" else [])
        for name in names:
            v = getattr(p, name)
            h = 1e-6 * v
            at = lambda x: float(_law_sum(p._replace(**{name: x}), depths))
            fd = (at(v + h) - at(v - h)) / (2 * float(np.ravel(h)[0]))
            assert float(np.ravel(getattr(grads, name))[0]) == pytest.approx(fd, rel=1e-5), name
        if given == "stiffness":
            assert float(grads.layer_stiffness[0]) > 0  # a stiffer layer pushes back harder
        else:
            assert float(grads.layer_rupture[0]) < 0  # a layer that ruptures deeper is softer


def test_the_fitness_derivative_in_a_layers_stiffness_matches_finite_differences(reduced, command):
    """The polish's derivative, on the reduced engine, where the layers load but do not rupture (a
    rupture moves by whole steps, which a finite difference sees and a derivative does not)."""
    p = _own_law_layers()
    p = p._replace(layer_force=p.layer_force * 0 + 100.0)
    reference = reduced.traces(p._replace(layer_stiffness=p.layer_stiffness * 1.2), command, prescribed=True)
    signals = command._replace(force=reference.force_N[0])
    xs = reduced.inputs(signals)
    f = jax.jit(lambda k: reduced.batch(p._replace(layer_stiffness=k), xs, Objective(), True, False)[0])
    k = jnp.asarray(p.layer_stiffness, jnp.float32)
    _, d = jax.jvp(f, (k,), (jnp.ones_like(k),))
    h = 0.02 * k
    fd = (f(k + h) - f(k - h)) / (2 * h[:, 0])
    assert np.all(np.abs(np.asarray(d)) > 0)
    np.testing.assert_allclose(np.asarray(d), np.asarray(fd), rtol=0.05)


def test_a_layers_law_is_named_parameters_with_values_boxes_and_apply(scene, scene_config):
    config = replace(scene_config, tissue=replace(scene_config.tissue, tip_law="exponential",
                                                  layers=(Layer(5.0, 1.2), Layer(8.0, 2.0, 3.0, 0.5))))
    gap = scene.gap_mm
    names = parameters.names(config)
    assert names[-10:] == tuple(f"layer{i}_{what}" for i in (1, 2) for what in
                                ("depth_mm", "force_N", "stiffness_N_per_mm", "stiffening_per_mm", "rupture_mm"))
    values = parameters.values(config, gap)
    assert (values["layer1_stiffness_N_per_mm"], values["layer1_stiffening_per_mm"]) == (5.0, 0.2)  # the tip's
    assert (values["layer2_stiffness_N_per_mm"], values["layer2_stiffening_per_mm"]) == (3.0, 0.5)
    free = ("layer1_stiffness_N_per_mm", "layer2_stiffening_per_mm", "tip_stiffness_N_per_mm")
    pset = parameters.choose(config, gap, free)
    assert (pset.lower, pset.upper, pset.log) == ((0.05, 0.01, 0.05), (50.0, 2.0, 50.0), (True, True, True))
    p = pset.apply(parameters.base_params(config, gap), jnp.array([[1.5, 0.25, 0.7]]))
    np.testing.assert_allclose(p.layer_stiffness, [[1500.0, 3000.0]], rtol=1e-6)
    np.testing.assert_allclose(p.layer_stiffening, [[0.0, 250.0]], rtol=1e-6)  # layer 1 follows the tip's b
    np.testing.assert_allclose(p.tip_stiffness, [700.0], rtol=1e-6)
    fitted = parameters.config_at(config, pset, [1.5, 0.25, 0.7]).tissue
    assert fitted.layers == (Layer(5.0, 1.2, 1.5), Layer(8.0, 2.0, 3.0, 0.25)) and fitted.tip_stiffness_N_per_mm == 0.7
    linear = replace(config, tissue=replace(config.tissue, tip_law="linear"))
    for cfg, fit, message in [
        (linear, ("layer1_stiffening_per_mm",), "layer1_stiffening_per_mm is the exponential and quadratic tip laws'"),
        (config, ("layer3_stiffness_N_per_mm",), "names layer 3, but the tissue has 2 layer"),
        (config, ("layer1_stiffnes_N_per_mm",), "known: .*layerI_stiffness_N_per_mm"),
    ]:
        with pytest.raises(InputError, match=message):
            parameters.choose(cfg, gap, fit)
    with pytest.raises(InputError, match="layer1_stiffness_N_per_mm value 1e\\+06 is outside the plausible range"):
        parameters.with_values(config, {"layer1_stiffness_N_per_mm": 1e6})


def test_a_layers_rupture_depth_is_a_named_parameter_that_sets_its_stiffness(scene, scene_config):
    """Each layer's stiffness and rupture depth imply each other in ``values``; freeing one clears the other, freeing
    both is refused, and a depth box that would reach past the rupture depth's is cut where they meet."""
    config = replace(scene_config, tissue=replace(scene_config.tissue, tip_law="exponential", cutting_force_N=0.3,
                                                  layers=(Layer(5.0, 1.2, 2.0), Layer(8.0, 2.0, rupture_mm=9.0))))
    gap = scene.gap_mm
    values = parameters.values(config, gap)
    b = values["tip_stiffening_per_mm"]
    assert values["layer1_rupture_mm"] == pytest.approx(5.0 + np.log((2.0 + b * 1.2) / (2.0 + b * 0.3)) / b, rel=1e-9)
    k2 = values["layer2_stiffness_N_per_mm"]
    assert (np.log((k2 + b * 2.0) / (k2 + b * 0.3)) / b) == pytest.approx(1.0, rel=1e-6)  # 8 → 9 mm
    pset = parameters.choose(config, gap, ("layer1_rupture_mm", "layer2_depth_mm", "layer2_stiffness_N_per_mm"))
    assert pset.upper[1] == 9.0  # layer 2's depth box [3, 13] cut at its rupture depth, which is held
    p = pset.apply(parameters.base_params(config, gap), jnp.array([[5.5, 7.0, 4.0]]))
    np.testing.assert_allclose(p.layer_rupture, [[5.5e-3, 0.0]], rtol=1e-6)  # layer 2 now by its stiffness
    np.testing.assert_allclose(p.layer_stiffness, [[2000.0, 4000.0]], rtol=1e-6)
    fitted = parameters.config_at(config, pset, [5.5, 7.0, 4.0]).tissue.layers
    assert fitted == (Layer(5.0, 1.2, rupture_mm=5.5), Layer(7.0, 2.0, 4.0))
    both = parameters.choose(config, gap, ("layer1_depth_mm", "layer1_rupture_mm"))
    assert both.upper[0] == both.lower[1] == pytest.approx(0.5 * (5.0 + values["layer1_rupture_mm"]))
    for fit, bounds, message in [
        (("layer1_stiffness_N_per_mm", "layer1_rupture_mm"), {}, "both set layer 1's stiffness: free one"),
        (("layer2_depth_mm", "layer2_rupture_mm"), {"layer2_depth_mm": (7.0, 9.5), "layer2_rupture_mm": (9.0, 10.0)},
         "layer2_depth_mm may reach 9.5 mm, below layer2_rupture_mm's 9 mm"),
    ]:
        with pytest.raises(InputError, match=message):
            parameters.choose(config, gap, fit, bounds)
    with pytest.raises(InputError, match="both set layer 1's stiffness: give one"):
        parameters.with_values(config, {"layer1_stiffness_N_per_mm": 1.0, "layer1_rupture_mm": 6.0})


@pytest.mark.slow
def test_a_layers_stiffness_is_identified_from_the_command_line_and_from_python(tmp_path, scene, reduced):
    """A 4 N/mm layer at 5 mm after a 1 N/mm capsule, in a force-only recording with 5 mN noise;
    the TOML declares the layer without a stiffness (its nominal value is the tip's, 1 N/mm) and names the
    recording's bristles (the scene's: a recording is otherwise fitted with a presliding travel of its own)."""
    tissue = Tissue(tip_stiffness_N_per_mm=1.0, cutting_force_N=0.3, layers=(Layer(5.0, 2.0, 4.0),))
    command = signals_from_command(drive.command(replace(SHORT, rotation=False), scene.gap_mm, scene.dt))
    tr = reduced.traces(_stack(tissue, tissue), command, prescribed=True)
    force = tr.force_N[0] + np.random.default_rng(3).normal(0.0, 0.005, len(command.t))
    ref = Reference(command.t, command.x * 1e3, force)
    path = tmp_path / "layered.csv"
    np.savetxt(path, np.column_stack([ref.t_s, ref.x_mm, ref.force_N]), delimiter=",", header="t_s,x_mm,force_N",
               comments="", fmt="%.9g")
    toml = tmp_path / "layered.toml"
    toml.write_text("[tissue]\ntip_stiffness_N_per_mm = 1.0\ncutting_force_N = 0.3\n"
                    "[[tissue.layers]]\ndepth_mm = 5.0\nforce_N = 2.0\n"
                    f"[friction]\nbristle_stiffness_N_per_mm2 = {scene.default_config().friction.bristle_stiffness_N_per_mm2}\n")
    fit = "k_N_per_mm,layer1_stiffness_N_per_mm"
    out = tmp_path / "run"
    assert cli.main(["identify", "--reference", str(path), "--config", str(toml), "--fit", fit, "--engine",
                     "reduced", "--particles", "12", "--iterations", "30", "--seed", "2", "--quiet",
                     "--set", f"contact_mm={scene.gap_mm}", "--out", str(out)]) == 0  # x is the scene's feed
    result = json.loads((out / "result.json").read_text())
    stiffness = result["parameters"]["layer1_stiffness_N_per_mm"]
    assert stiffness["free"] is True and stiffness["value"] == pytest.approx(4.0, rel=0.02)
    assert result["fit"]["force_r2"] > 0.99
    config = replace(scene.default_config(), tissue=replace(tissue, layers=(Layer(5.0, 2.0),)))
    settings = IdentifyConfig(pso=pso.PSOConfig(n_particles=12, max_iterations=30, fit_target=0.0),
                                             fit=tuple(fit.split(",")), seed=2)
    with pytest.warns(UserWarning, match="no deformation"):
        python = identification.identify(ref, scene, config, settings, engine=reduced, progress=False)
    assert python.names == tuple(fit.split(","))
    assert python.estimates[0][1] == pytest.approx(4.0, rel=0.02)


def test_the_quadratic_law_is_okamuras_polynomial_with_the_exponentials_slope_and_curvature_at_contact():
    k, b = 0.4, 0.8  # N/mm, 1/mm: the units cancel in u·b
    u = np.linspace(0.0, 6.0, 61)
    quadratic = interaction.tip_force(u, k, b, np, quadratic=1.0)
    np.testing.assert_allclose(quadratic, k * u + k * b / 2 * u**2, rtol=1e-12, atol=0)
    np.testing.assert_allclose(interaction.tip_compression(quadratic, k, b, np, quadratic=1.0), u, rtol=0, atol=1e-12)
    exponential = interaction.tip_force(u, k, b, np)
    assert np.all(exponential[1:] > quadratic[1:])  # the exponential's higher terms, all positive
    h = 1e-4
    for law in (0.0, 1.0):
        f = lambda x: interaction.tip_force(x, k, b, np, quadratic=law)
        assert (f(h) - f(0.0)) / h == pytest.approx(k, rel=1e-3)  # slope k_tip at contact
        assert (f(2 * h) - 2 * f(h) + f(0.0)) / h**2 == pytest.approx(k * b, rel=1e-3)  # curvature k_tip·b


def test_the_intervals_see_where_a_rupture_moves_by_a_difference_not_a_derivative(reduced, scene, scene_config, command):
    """A layer's rupture depth and force and the capsule's puncture force move a drop by whole steps: their Jacobian
    columns are central differences of the residuals (a derivative is zero there), so the drop's steps count."""
    from axial_jax.optim import uncertainty

    tissue = Tissue(tip_stiffness_N_per_mm=0.5, puncture_force_N=1.0, cutting_force_N=0.3,
                    layers=(Layer(5.0, 2.0, rupture_mm=5.6),))
    config = replace(scene_config, tissue=tissue)
    pset = parameters.choose(config, scene.gap_mm, ("k_N_per_mm", "layer1_rupture_mm", "layer1_force_N",
                                                    "puncture_force_N"))
    base = parameters.base_params(config, scene.gap_mm)
    signals = command._replace(force=reduced.traces(interaction.broadcast(base, 1), command, prescribed=True).force_N[0])
    theta = np.array([[2.165, 5.6, 2.0, 1.0]])
    r, jac, _ = uncertainty.residuals(reduced, signals, theta, Objective(), base, pset)
    for i, h in ((1, uncertainty.EVENT_STEP_MM), (2, 0.02), (3, 0.01)):
        step = np.zeros_like(theta)
        step[0, i] = h
        plus, _, _ = uncertainty.residuals(reduced, signals, theta + step, Objective(), base, pset)
        minus, _, _ = uncertainty.residuals(reduced, signals, theta - step, Objective(), base, pset)
        np.testing.assert_allclose(jac[0, :, i], (plus - minus)[0] / (2 * h), rtol=1e-4, atol=1e-3)
        assert np.abs(jac[0, :, i]).max() > 10 * np.abs(jac[0, :, 0]).max()  # the drop's steps, against k's
    noisy = r + np.random.default_rng(0).normal(0.0, 1e-3, r.shape)
    summary = uncertainty.summary(noisy, jac, np.zeros(r.shape[1], int), theta[0], pset, Objective(), step_mm=0.012)
    low, high = summary["ci95"][1]  # the drop is placed to within one step of travel, not more sharply
    assert low <= 5.6 - 0.012 and high >= 5.6 + 0.012 and high - low < 0.1
