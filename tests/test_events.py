"""What a recording says by itself: its noise, its contact and its ruptures, against generators with known truth
(benchmarks/generator.py: a model that is not ours)."""

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest

import axial_jax
from axial_jax.data import events
from axial_jax.data.reference import Reference
from axial_jax.identification import detected
from axial_jax.model.scene import Scene

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import generator  # noqa: E402

SEEDS = range(6)


def generated(seed, layers=3, **fields):
    return generator.record(generator.draw(seed, layers, **fields), seed)


def from_contact(ref, contact):
    """The recording from the contact on: no pre-contact window."""
    keep = ref.x_mm >= contact
    return Reference(ref.t_s[keep] - ref.t_s[keep][0], ref.x_mm[keep], ref.force_N[keep])


NOISES = {"white": dict(coloured_noise_N=0.0, white_noise_N=0.02),
          "coloured": dict(white_noise_N=0.002, band_hz=20.0),
          "digitised": dict(digitise_mm=0.3),
          "quantised": dict(quantum_N=0.02, coloured_noise_N=0.003, white_noise_N=0.002)}


@pytest.mark.parametrize("kind", NOISES)
@pytest.mark.parametrize("window", [True, False], ids=["pre-contact", "no-pre-contact"])
def test_noise_within_a_factor_1_5_of_the_truth(kind, window):
    fields = dict(NOISES[kind], digitise_mm=0.2) if kind == "digitised" and not window else NOISES[kind]
    for seed in SEEDS:
        ref, truth = generated(seed, **fields)
        if not window:
            ref = from_contact(ref, truth["contact_mm"])
        ratio = events.noise_std(ref) / truth["noise_std_N"]
        assert 1 / 1.5 <= ratio <= 1.5, (seed, ratio)


def test_noise_of_a_known_sigma_under_a_curve_and_outliers_and_the_quantisation_floor():
    t = np.linspace(0.0, 5.0, 20_000)
    smooth = 2.0 * np.sin(t) + t ** 2
    y = smooth + np.random.default_rng(2).normal(0.0, 0.03, t.size)
    y[::500] += 5.0
    assert events.noise_std(Reference(t, t, y)) == pytest.approx(0.03, rel=0.15)
    assert events.noise_std(Reference(t, t, smooth)) < 1e-3
    quantised = np.round(smooth / 0.002) * 0.002
    assert events.quantum(quantised) == pytest.approx(0.002)
    assert events.noise_std(Reference(t, t, quantised)) >= 0.002 / np.sqrt(12) * 0.999


def test_the_insertion_speed_and_the_fit_step_it_allows():
    speeds = []
    for seed in SEEDS:
        ins = generator.draw(seed, 2)
        ref, _ = generator.record(ins, seed)
        speeds.append(events.speed_mm_s(ref) / ins.velocity_mm_s)
    np.testing.assert_allclose(speeds, 1.0, atol=2e-3)
    t = np.linspace(0.0, 10.0, 2001)
    at = lambda v: Reference(t, v * t, np.zeros_like(t))
    assert events.speed_mm_s(Reference(t, np.full_like(t, 3.0), t)) == 0.0
    steps = [detected.timestep_s([at(v)], 1e-3) for v in (0.5, 1.0, 2.0, 2.6, 4.0, 5.0, 12.3)]
    np.testing.assert_allclose(steps, [4e-3, 4e-3, 4e-3, 3e-3, 2e-3, 1e-3, 1e-3])  # ≤ 8 µm a step, ≤ 4 steps
    assert detected.timestep_s([at(1.0), at(5.0)], 1e-3) == 1e-3  # the fastest recording's
    assert detected.timestep_s([at(0.0)], 1e-3) == 1e-3
    assert axial_jax.timestep_s is detected.timestep_s  # public, as the README's "From Python" uses it


def test_noise_interpolated_between_independent_points_is_read_on_points_that_far_apart():
    """Noise linearly interpolated between independent values every 10 samples, over 2,000 samples of a curve and
    no pre-contact window: the segments' quadratics follow it (0.56-0.72 of its std); every 8th sample does not."""
    t = np.linspace(0.0, 5.0, 2000)
    for seed in range(6):
        knots = np.arange(0, len(t) + 10, 10)
        noise = np.interp(np.arange(len(t)), knots, np.random.default_rng(seed).normal(0.0, 0.03, len(knots)))
        ref = Reference(t, t, 2.0 * np.sin(t) + t**2 + noise)
        assert not events.pre_contact(ref).any()
        assert 0.75 <= events.noise_std(ref) / noise.std() <= 1.25, seed
        assert events._segment_scatter(ref.force_N) / noise.std() < 0.75


@pytest.mark.parametrize("layers", [2, 3])
def test_contact_within_a_fraction_of_a_mm_with_tare(layers):
    errors = []
    for seed in SEEDS:
        ref, truth = generated(seed, layers)
        errors.append(events.contact_mm(ref) - truth["contact_mm"])
    assert np.max(np.abs(errors)) < 0.7 and np.median(np.abs(errors)) < 0.25, errors


@pytest.mark.parametrize("layers", [2, 3])
def test_ruptures_within_half_a_mm(layers):
    for seed in SEEDS:
        ref, truth = generated(seed, layers, digitise_mm=0.1 if seed % 2 else None)
        found = events.ruptures(ref)
        known = [truth["capsule"]] + truth["layers"]
        assert len(found) == len(known), (seed, [r.to_dict() for r in found])
        for got, want in zip(found, known):
            assert abs(got.x_mm - want["x_mm"]) < 0.5, (seed, got, want)
            assert got.drop_N == pytest.approx(want["drop_N"], abs=0.15 + 0.15 * want["drop_N"])


def test_no_false_ruptures_without_internal_layers():
    for seed in SEEDS:
        ref, truth = generated(seed, 0, coloured_noise_N=0.04)
        found = events.ruptures(ref)
        assert len(found) == 1 and abs(found[0].x_mm - truth["capsule"]["x_mm"]) < 0.5


def held_then_withdrawn(ref, hold_s=2.0, withdraw_mm=0.0, rate_hz=500.0):
    """The recording, then the needle held at its deepest x while the force relaxes by a third (a tissue's stress
    relaxation), then withdrawn ``withdraw_mm`` at the insertion's speed with the friction reversed."""
    t_hold = np.arange(1, int(hold_s * rate_hz) + 1) / rate_hz
    f_hold = ref.force_N[-1] * (2 / 3 + np.exp(-t_hold / 0.4) / 3)
    speed = events.speed_mm_s(ref)
    t_back = np.arange(1, int(withdraw_mm / speed * rate_hz) + 1) / rate_hz
    x_back = ref.x_mm[-1] - speed * t_back
    noise = np.random.default_rng(1).normal(0.0, 0.01, t_hold.size + t_back.size)
    return Reference(np.r_[ref.t_s, ref.t_s[-1] + t_hold, ref.t_s[-1] + hold_s + t_back],
                     np.r_[ref.x_mm, np.full(t_hold.size, ref.x_mm[-1]), x_back],
                     np.r_[ref.force_N, f_hold, -0.3 * np.ones_like(t_back)] + np.r_[np.zeros(ref.t_s.size), noise])


@pytest.mark.parametrize("withdraw_mm", [0.0, 20.0], ids=["held", "withdrawn"])
def test_a_hold_or_a_withdrawal_after_the_insertion_is_no_rupture_and_is_left_out(withdraw_mm):
    for seed in SEEDS[:3]:
        ref, _ = generated(seed, 2)
        longer = held_then_withdrawn(ref, withdraw_mm=withdraw_mm)
        assert events.insertion_end(ref) == len(ref.t_s)  # nothing follows the deepest point
        assert len(ref.t_s) - 3 <= events.insertion_end(longer) <= len(ref.t_s)  # within END_MM of it
        assert [r.x_mm for r in events.ruptures(longer)] == pytest.approx([r.x_mm for r in events.ruptures(ref)],
                                                                          abs=0.05)
        assert events.contact_mm(longer) == pytest.approx(events.contact_mm(ref), abs=0.05)
        (cut,), (note,) = detected.insertions([longer])
        assert len(cut.t_s) == events.insertion_end(longer) and np.array_equal(cut.force_N, longer.force_N[:len(cut.t_s)])
        assert ("withdrawn by 20" if withdraw_mm else "where it is held") in note and "--whole-recording" in note
        assert detected.insertions([ref]) == ([ref], [])


def test_a_stop_during_the_insertion_is_no_rupture_and_is_left_out():
    for seed in SEEDS[:3]:
        ref, _ = generated(seed, 2)
        longer, i, n = generator.stopped(ref, stop_s=1.5)
        found = events.pauses(longer)
        assert set(range(i, i + n)) <= set(found) and len(found) <= n + 6  # the stop, and a sample or two beside it
        assert [r.x_mm for r in events.ruptures(longer)] == pytest.approx([r.x_mm for r in events.ruptures(ref)],
                                                                          abs=0.05)
        assert events.contact_mm(longer) == pytest.approx(events.contact_mm(ref), abs=0.05)
        (cut,), (note,) = detected.insertions([longer])
        assert len(cut.t_s) == len(longer.t_s) - len(found) and "stands during the insertion" in note
        assert cut.t_s[-1] == longer.t_s[-1]  # the stop's time stays: the twin stands as long as the needle did
        keep = np.setdiff1d(np.arange(len(longer.t_s)), found)  # and no sample beside it stands for it in the fit
        assert np.array_equal(cut.sample_weights_s(), longer.sample_weights_s()[keep])
        assert cut.sample_weights_s().max() < 0.02 and np.sum(cut.sample_weights_s()) < longer.t_s[-1] - 1.4
    rng = np.random.default_rng(0)
    for seed in SEEDS:  # no stop where the needle moves on: slowly, sampled coarsely, speeding up, its x noisy
        for fields in ({}, dict(velocity_mm_s=1.0), dict(rate_hz=(100.0, 120.0)), dict(digitise_mm=0.3)):
            ref, _ = generated(seed, 2, **fields)
            assert events.pauses(ref).size == 0, (seed, fields)
        travel = ref.x_mm - ref.x_mm[0]
        ramp = Reference(ref.t_s, ref.x_mm[0] + travel ** 2 / travel[-1], ref.force_N)
        noisy = Reference(ref.t_s, ref.x_mm + rng.normal(0.0, 0.02, ref.t_s.size), ref.force_N)
        assert events.pauses(ramp).size == 0 and events.pauses(noisy).size == 0, seed


def test_a_sensors_glitches_are_found_and_no_tissue_event_is_one():
    for seed in SEEDS:
        for digitise in (None, 0.1, 0.3):
            ref, _ = generated(seed, 2 + seed % 2, digitise_mm=digitise)
            assert events.glitches(ref).size == 0, (seed, digitise)  # ruptures, peaks and drops are no glitches
        ref, _ = generated(seed, 2 + seed % 2)
        rng = np.random.default_rng(seed)
        starts = np.sort(rng.choice(np.arange(1, len(ref.t_s) - 4, 5), 4, replace=False))  # apart
        lengths = (1, 2, 3, 1) if seed % 2 else (3, 1, 2, 2)  # spikes of 1 to 3 samples
        runs = [start + np.arange(n) for start, n in zip(starts, lengths)]
        force = ref.force_N.copy()
        for run in runs:  # 30-300 × the noise, either way, each sample of a run its own height
            force[run] += rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 3.0, len(run))
        spiky = Reference(ref.t_s, ref.x_mm, force)
        at = np.concatenate(runs)
        assert list(events.glitches(spiky)) == list(at), seed
        (clean,), (note,) = detected.without_glitches([spiky])
        assert len(clean.t_s) == len(ref.t_s) - len(at) and f"{len(at)} force sample(s)" in note
        assert [r.x_mm for r in events.ruptures(clean)] == pytest.approx([r.x_mm for r in events.ruptures(ref)],
                                                                         abs=0.1)
        assert detected.without_glitches([ref]) == ([ref], [])


@pytest.mark.parametrize("kind", ["5 µm noise", "20 µm noise", "10 µm quantum"])
def test_the_positions_noise_is_read_in_time_and_the_twin_follows_it_smoothed(kind):
    for seed in SEEDS[:3]:
        ref, _ = generated(seed, 2)
        rng = np.random.default_rng(seed)
        if "quantum" in kind:
            x, sigma = np.round(ref.x_mm / 0.01) * 0.01, 0.01 / np.sqrt(12)
        else:
            sigma = float(kind.split()[0]) * 1e-3
            x = ref.x_mm + rng.normal(0.0, sigma, ref.x_mm.size)
        noisy = Reference(ref.t_s, x, ref.force_N)
        assert events.motion_noise(ref) < 0.05 * sigma  # the generator's irregular samples of an exact motion
        assert 0.8 < events.motion_noise(noisy) / sigma < 1.3
        (smooth,), (note,) = detected.steady_motion([noisy])
        assert "µm of noise" in note and "smoothed over" in note
        moving = ref.x_mm > ref.x_mm[0] + 2.0  # past the start, whose acceleration the moving mean rounds off
        error = np.sqrt(np.mean((smooth.x_mm - ref.x_mm)[moving] ** 2))
        assert error < sigma / 3, (seed, kind, error)
        speed = np.diff(smooth.x_mm[moving]) / np.diff(smooth.t_s[moving])
        window = int(0.05 / ref.sample_interval_s)  # the speed over 50 ms, as the twin's friction sees it
        over = (smooth.x_mm[moving][window:] - smooth.x_mm[moving][:-window]) / (
            smooth.t_s[moving][window:] - smooth.t_s[moving][:-window])
        assert np.percentile(np.abs(over / events.speed_mm_s(ref) - 1), 95) < 0.02 and speed.min() > 0
        assert detected.steady_motion([ref]) == ([ref], [])


@pytest.fixture(scope="module")
def insertion_csv(tmp_path_factory):
    """A short generated insertion with two internal layers, as a rig file, and its truth."""
    ins = generator.draw(3, 2, velocity_mm_s=8.0)
    ref, truth = generator.record(ins, 3)
    path = tmp_path_factory.mktemp("gen") / "insertion.csv"
    path.write_text(ref.to_csv())
    return path, truth


@pytest.mark.slow
def test_layers_auto_end_to_end(insertion_csv, tmp_path, capsys):
    from axial_jax.cli import main as cli

    path, truth = insertion_csv
    out, other = tmp_path / "run", tmp_path / "other.csv"  # another insertion of the tissue, predicted by its layers
    ins = generator.draw(3, 2, velocity_mm_s=8.0)
    other.write_text(generator.record(dataclasses.replace(ins, contact_mm=ins.contact_mm + 1.5), 4)[0].to_csv())
    argv = ["identify", "--reference", str(path), "--layers", "auto", "--fit", "k_N_per_mm,contact_mm",
            "--particles", "4", "--iterations", "2", "--engine", "reduced", "--validate", str(other), "--out", str(out)]
    assert cli.main(argv) == 0
    assert "2 layer(s) found" in capsys.readouterr().err
    result = json.loads((out / "result.json").read_text())
    (predicted,) = result["validation"]
    assert {f"layer{i}_{n}" for i in (1, 2) for n in ("depth_mm", "rupture_mm", "force_N")} <= set(predicted["tissue"])
    assert np.isfinite(predicted["force_r2"]) and predicted["parameters"]["contact_mm"] > truth["contact_mm"]
    found = result["layers_detected"]
    assert [abs(f["x_mm"] - t["x_mm"]) < 0.5 for f, t in zip(found, truth["layers"])] == [True, True]
    assert set(found[0]) == {"depth_mm", "x_mm", "force_N", "drop_N"}
    assert abs(result["contact_detected_mm"] - truth["contact_mm"]) < 0.7
    free = result["parameter_set"]["free"]
    assert {f"layer{i}_{n}" for i in (1, 2) for n in ("depth_mm", "rupture_mm", "force_N")} <= set(free)
    bounds = result["parameter_set"]["bounds"]
    for i, (f, t) in enumerate(zip(found, truth["layers"]), start=1):  # the rupture boxed around the drop
        lo, hi = bounds[f"layer{i}_rupture_mm"]  # in the recording's x against the detected contact
        assert lo < t["x_mm"] - result["contact_detected_mm"] < hi and hi - lo <= 2.5
        assert lo >= bounds[f"layer{i}_depth_mm"][1]
    lo, hi = result["parameter_set"]["bounds"]["contact_mm"]
    assert lo < truth["contact_mm"] < hi and hi - lo <= 4.0
    assert result["noise_std"]["force_N"] == pytest.approx(truth["noise_std_N"], rel=0.5)
    assert result["parameter_set"]["bounds"]["k_N_per_mm"] == list(detected.FORCE_ONLY_K_BOX)  # force alone
    anchors = result["parameter_set"]["anchors"]  # the layers' depths searched in the recording's x
    assert anchors == {f"layer{i}_{what}": {"anchor": "contact_mm", "at": result["contact_detected_mm"]}
                       for i in (1, 2) for what in ("depth_mm", "rupture_mm")}


@pytest.mark.slow
def test_a_recording_of_the_force_alone_is_fitted_over_its_insertion_unless_told():
    from axial_jax.optim import pso

    ref = generator.record(generator.draw(3, 2, velocity_mm_s=8.0), 3)[0]
    longer = held_then_withdrawn(ref, hold_s=1.0)
    longer = Reference(longer.t_s + 1.766e9, longer.x_mm, longer.force_N)  # a log on the epoch's clock
    scene = Scene()
    quick = dict(pso=pso.PSOConfig(n_particles=4, max_iterations=2), repeats=1, refine=None, diagnostics=False,
                 fit=("k_N_per_mm", "contact_mm"))
    with pytest.warns(UserWarning, match="are left out"):
        result = axial_jax.identify(longer, scene, scene.default_config(),  # its fit, for fit.csv
                                    axial_jax.IdentifyConfig.recording(**dict(quick, diagnostics=True)), progress=False)
    assert len(result.references[0].t_s) == events.insertion_end(longer) < len(longer.t_s)
    written = np.array([float(line.split(",")[0]) for line in result.fit_csv().splitlines()[1:]])
    np.testing.assert_allclose(written - 1.766e9, result.references[0].t_s - 1.766e9, atol=1e-5)
    whole = axial_jax.identify(longer, scene, scene.default_config(),
                               axial_jax.IdentifyConfig.recording(force_only_insertion=False, **quick), progress=False)
    assert whole.references[0] is longer and not any("left out" in w for w in whole.warnings)


@pytest.mark.slow
def test_a_recording_whose_position_is_noisy_is_followed_smoothed_and_its_glitches_left_out():
    from axial_jax.optim import pso

    ref = generator.record(generator.draw(3, 2, velocity_mm_s=8.0), 3)[0]
    force = ref.force_N.copy()
    force[len(force) // 2] += 2.0  # and a glitch
    noisy = Reference(ref.t_s, ref.x_mm + np.random.default_rng(0).normal(0.0, 0.005, ref.x_mm.size), force)
    scene = Scene()
    quick = dict(pso=pso.PSOConfig(n_particles=4, max_iterations=2), repeats=1, refine=None, diagnostics=False,
                 fit=("k_N_per_mm", "contact_mm"))
    with pytest.warns(UserWarning, match="µm of noise: the twin follows it smoothed"):
        result = axial_jax.identify(noisy, scene, scene.default_config(), axial_jax.IdentifyConfig.recording(**quick),
                                    progress=False)
    despiked = detected.without_glitches([noisy])[0][0]
    assert np.array_equal(result.references[0].x_mm, detected.steady_motion([despiked])[0][0].x_mm)
    assert len(result.references[0].t_s) == len(noisy.t_s) - 1
    assert any("1 force sample(s) leave the level" in w for w in result.warnings)


def test_a_layers_depth_searched_in_the_recordings_frame_stays_where_the_recording_has_it():
    from axial_jax.model import parameters

    plain = parameters.ParameterSet(("contact_mm", "layer1_depth_mm", "k_N_per_mm"), (4.0, 10.0, 0.5),
                                    (8.0, 13.0, 200.0), (False, False, True), (), 20.0)
    pset = parameters.anchored(plain, ["layer1_depth_mm"], "contact_mm", 6.0)
    u = np.array([[0.5, 0.4, 0.3], [0.75, 0.4, 0.3], [0.0, 1.0, 1.0]])
    box, free = pset.box(np.float64, xp=np), plain.box(np.float64, xp=np)
    theta, unanchored = box.to_physical(u, xp=np), free.to_physical(u, xp=np)
    assert theta[:, 0] + theta[:, 1] == pytest.approx(6.0 + unanchored[:, 1])  # contact + depth: the layer's x
    assert theta[:, [0, 2]] == pytest.approx(unanchored[:, [0, 2]])  # the others as without anchors
    assert np.asarray(pset.box().to_unit(np.asarray(theta, np.float32))) == pytest.approx(u, abs=1e-6)
    assert pset.to_dict()["anchors"] == {"layer1_depth_mm": {"anchor": "contact_mm", "at": 6.0}}
    with pytest.raises(ValueError):
        parameters.anchored(plain, ["layer1_depth_mm"], "force_bias_N", 0.0)


def test_the_first_swarm_starts_one_particle_at_what_the_recording_shows():
    import jax.numpy as jnp

    from axial_jax.identification import driver
    from axial_jax.model import parameters
    from axial_jax.optim import pso

    pset = parameters.ParameterSet(("contact_mm", "k_N_per_mm"), (4.0, 0.5), (8.0, 200.0), (False, True),
                                   (("contact_mm", 7.0), ("k_N_per_mm", 10.0)), 20.0)
    config = pso.PSOConfig(n_particles=5, max_iterations=2)
    states = driver._start(0, 3, 2, config, jnp.zeros(3, jnp.float32))
    seeded = np.asarray(driver._seeded(states, pset).x)
    assert pset.box(np.float64, xp=np).to_physical(seeded[0, 0], xp=np) == pytest.approx([7.0, 10.0], rel=1e-5)
    assert seeded[0, 1:] == pytest.approx(np.asarray(states.x)[0, 1:]) and seeded[1:] == pytest.approx(
        np.asarray(states.x)[1:])  # the others explore from where they were drawn


def test_further_starts_take_the_next_swarms_first_particles_then_their_second():
    import jax.numpy as jnp

    from axial_jax.identification import driver
    from axial_jax.model import parameters
    from axial_jax.optim import pso

    pset = parameters.ParameterSet(("contact_mm", "k_N_per_mm"), (4.0, 0.5), (8.0, 200.0), (False, True),
                                   (("contact_mm", 7.0), ("k_N_per_mm", 10.0)), 20.0)
    states = driver._start(0, 2, 2, pso.PSOConfig(n_particles=5, max_iterations=2), jnp.zeros(2, jnp.float32))
    starts = [np.array([5.0, 1.0]), np.array([6.0, 100.0])]
    x = np.asarray(driver._seeded(states, pset, starts).x)
    at = lambda u: pset.box(np.float64, xp=np).to_physical(u, xp=np)
    assert at(x[0, 0]) == pytest.approx([7.0, 10.0], rel=1e-5)
    assert at(x[1, 0]) == pytest.approx([5.0, 1.0], rel=1e-5) and at(x[0, 1]) == pytest.approx([6.0, 100.0], rel=1e-5)
    assert x[1, 1:] == pytest.approx(np.asarray(states.x)[1, 1:])


@pytest.mark.parametrize("flags, message", [
    (["--layers", "0"], "'auto' or a positive number"),
    (["--layers", "many"], "'auto' or a positive number"),
    (["--layers", "5"], "rupture(s) after the capsule"),
    (["--no-reference"], "--layers reads the layers from a recording"),
])
def test_bad_layers_are_one_line_errors(insertion_csv, tmp_path, capsys, flags, message):
    from axial_jax.cli import main as cli

    path, _ = insertion_csv
    reference = [] if flags == ["--no-reference"] else ["--reference", str(path)]
    flags = ["--layers", "auto"] if not reference else flags
    out = tmp_path / "out"
    assert cli.main(["identify", *reference, *flags, "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("axial-jax: error:") and message in err, err
    assert not out.exists()


@pytest.mark.parametrize("value, reference, message", [
    ('"auto"', False, "--layers reads the layers from a recording"),
    ("0", True, "[tissue] layers must be 'auto' or a positive number"),
])
def test_toml_layers_are_checked(insertion_csv, tmp_path, capsys, value, reference, message):
    from axial_jax.cli import main as cli

    config = tmp_path / "c.toml"
    config.write_text(f"[tissue]\nlayers = {value}\n")
    argv = ["identify", "--config", str(config), "--quiet", "--out", str(tmp_path / "out")]
    assert cli.main(argv + (["--reference", str(insertion_csv[0])] if reference else [])) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_generator_script_writes_recordings_and_their_truth(tmp_path):
    from axial_jax.data.recording import read

    assert generator.main(["--seeds", "1,2", "--layers", "2", "--digitise-mm", "0.1", "--out", str(tmp_path)]) == 0
    ref = read(tmp_path / "insertion_2.csv")
    truth = json.loads((tmp_path / "insertion_2.json").read_text())
    assert ref.columns == ("t_s", "x_mm", "force_N") and len(truth["layers"]) == 2
    steps = np.diff(ref.t_s)
    assert 1 / 1000 - 1e-9 <= steps.min() and steps.max() <= 1 / 200 + 1e-9
    assert generator.main(["--seeds", "x"]) == 2


FREE = ("k_N_per_mm", "tip_stiffness_N_per_mm", "puncture_force_N", "cutting_force_N", "contact_mm", "force_bias_N")


def test_tare_and_cutting_force_searched_in_narrow_boxes_that_hold_the_truth():
    config = Scene().default_config()
    for seed in SEEDS:
        ref, truth = generated(seed, 2)
        bounds = detected.from_recording(ref, config, FREE, {}, (), "auto").bounds
        lo, hi = bounds["force_bias_N"]
        assert lo <= truth["tare_N"] <= hi and hi - lo <= 6 * truth["noise_std_N"], (seed, lo, hi, truth["tare_N"])
        lo, hi = bounds["cutting_force_N"]
        cutting = truth["insertion"]["cutting_force_N"]
        assert lo <= cutting <= hi and hi / lo <= 25, (seed, lo, hi, cutting)
        alone = detected.from_recording(from_contact(ref, truth["contact_mm"]), config, FREE, {}, (), None)
        assert "force_bias_N" not in alone.bounds  # no pre-contact window: the default box


def test_a_capsule_weaker_than_the_scenes_cutting_force_starts_below_it():
    """A capsule rupturing at 0.2 N under the scene's 0.25 N cutting force: the start the recording gives is a
    tissue (cutting below puncture), whether the cutting force is fitted or not; a user's own is kept."""
    config = Scene().default_config()
    assert config.tissue.cutting_force_N > 0.2
    ref, truth = generated(0, 0, capsule_force_N=0.2, cutting_force_N=0.05, capsule_linear_N_per_mm=0.01,
                           capsule_quadratic_N_per_mm2=0.004, coulomb_N_per_mm=0.005, coloured_noise_N=0.004,
                           white_noise_N=0.002)
    assert truth["capsule"]["force_N"] - truth["tare_N"] == pytest.approx(0.2)
    for fit in (FREE, ("k_N_per_mm", "puncture_force_N", "contact_mm")):
        tissue = detected.from_recording(ref, config, fit, {}, (), None).config.tissue
        assert tissue.puncture_force_N == pytest.approx(0.2, rel=0.3)
        assert 0 < tissue.cutting_force_N < tissue.puncture_force_N
    held = dataclasses.replace(config, tissue=dataclasses.replace(config.tissue, cutting_force_N=0.04))
    tissue = detected.from_recording(ref, held, ("k_N_per_mm",), {}, ("cutting_force_N",), None).config.tissue
    assert tissue.cutting_force_N == 0.04 and tissue.puncture_force_N > 0.04


def test_each_recording_of_a_joint_fit_searches_its_own_tare():
    pairs = [generated(seed, 0, tare_N=tare) for seed, tare in ((0, 0.1), (1, -0.05), (2, 0.3))]
    setup = detected.from_recordings([ref for ref, _ in pairs], Scene().default_config(), FREE, {}, ())
    for (lo, hi), (_, truth) in zip(setup.own_boxes["force_bias_N"], pairs):
        assert lo <= truth["tare_N"] <= hi
    assert setup.bounds["force_bias_N"][0] <= -0.05 and setup.bounds["force_bias_N"][1] >= 0.3


def test_the_search_starts_on_the_capsules_curve_and_at_the_friction_the_cutting_shows():
    """The start the detection gives a free tip law (fitted to the capsule's rise) draws the generator's quadratic
    rise closer than the start at the rise's mean slope; a free friction scale starts where the scene's friction at
    the recording's speed draws the generator's friction along the inserted length, the cutting force and each
    layer's rupture force at the generator's (the line of the levels between ruptures)."""
    from dataclasses import replace

    from axial_jax.model import interaction, parameters

    base = Scene().default_config()
    config = replace(base, tissue=replace(base.tissue, tip_law="exponential"))
    fit = FREE + ("tip_stiffening_per_mm", "friction_scale")
    for seed in SEEDS:
        ins = generator.draw(seed, 2)
        ref, truth = generator.record(ins, seed)
        setup = detected.from_recording(ref, config, fit, {}, (), "auto")
        values = parameters.values(setup.config, 0.0)
        x = ins.contact_mm + np.linspace(0.0, ins.capsule_mm(), 200)
        depth = x - ins.contact_mm
        want = ins.capsule_linear_N_per_mm * depth + ins.capsule_quadratic_N_per_mm2 * depth**2
        found = np.maximum(x - setup.contact_mm, 0.0)  # from the detected contact
        start = interaction.tip_force(found, values["tip_stiffness_N_per_mm"], values["tip_stiffening_per_mm"], np)
        slope = (truth["capsule"]["force_N"] - truth["tare_N"]) / truth["capsule"]["depth_mm"]
        mean_slope = interaction.tip_force(found, slope, base.tissue.tip_stiffening_per_mm, np)
        rms = lambda f: float(np.sqrt(np.mean((f - want) ** 2)))
        assert rms(start) < 0.06 and rms(start) < rms(mean_slope) / 10, (seed, rms(start), rms(mean_slope))
        drawn = setup.start["friction_scale"] * config.friction.per_length_N_per_mm(ins.velocity_mm_s)
        friction = ins.coulomb_N_per_mm + ins.viscous_Ns_per_mm2 * ins.velocity_mm_s
        assert drawn == pytest.approx(friction, rel=0.3), seed
        assert values["cutting_force_N"] == pytest.approx(ins.cutting_force_N, rel=0.1), seed  # the levels' line
        tip = [layer.force_N for layer in setup.config.tissue.layers]  # the tip's force at each layer's rupture
        assert tip == pytest.approx([ins.cutting_force_N + layer.force_N for layer in ins.layers], rel=0.1), seed


def test_the_friction_per_inserted_length_is_the_steady_sliding_level():
    from axial_jax.model.friction import Friction

    lugre = Friction()
    assert lugre.per_length_N_per_mm(0.0) == pytest.approx(lugre.static_N_per_mm)
    assert lugre.per_length_N_per_mm(100.0) == pytest.approx(lugre.coulomb_N_per_mm + lugre.viscous_Ns_per_mm2 * 100)
    assert Friction(model="coulomb").per_length_N_per_mm(7.0) == Friction().coulomb_N_per_mm
