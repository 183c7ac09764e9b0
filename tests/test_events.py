"""What a recording says by itself: its noise, its contact and its ruptures, against generators with known truth
(benchmarks/generator.py: a model that is not ours)."""

import sys
from pathlib import Path

import numpy as np
import pytest

from axial_jax.data import events
from axial_jax.data.reference import Reference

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
          "digitised": dict(digitise_mm=0.2),
          "quantised": dict(quantum_N=0.02, coloured_noise_N=0.003, white_noise_N=0.002)}


@pytest.mark.parametrize("kind", NOISES)
@pytest.mark.parametrize("window", [True, False], ids=["pre-contact", "no-pre-contact"])
def test_noise_within_a_factor_1_5_of_the_truth(kind, window):
    fields = dict(NOISES[kind], digitise_mm=0.1) if kind == "digitised" and not window else NOISES[kind]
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
