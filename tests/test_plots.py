"""Figures a reader can trust: units on the axes, plain ticks, what error bars are, the intervals drawn."""

import numpy as np
import pytest
from matplotlib.patches import Ellipse

from axial_jax.output import plots

TRUTH = {"k_N_per_mm": 2.165, "c_Ns_per_mm": 0.754}


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plots.plt.close("all")


def _ticks(ax):
    ax.figure.canvas.draw()
    return [t.get_text() for t in ax.get_xticklabels() + ax.get_yticklabels()], \
        ax.xaxis.get_offset_text().get_text() + ax.yaxis.get_offset_text().get_text()


def test_one_estimate_is_not_hidden_and_the_axes_stay_readable():
    ax = plots.scatter([2.1651], [0.7539], TRUTH).axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["estimates (n=1)", "truth"]  # no mean drawn over the one point
    ticks, offset = _ticks(ax)
    assert offset == "" and 3 <= len(ax.get_xticks()) <= 7
    lo, hi = ax.get_xlim()
    assert hi - lo >= 0.004  # ±0.1 % of k at least: tick labels that do not overlap
    assert ax.get_xlabel() == "k (N/mm)" and ax.get_ylabel() == "c (N·s/mm)"


def test_a_tight_cluster_has_no_offset_notation():
    rng = np.random.default_rng(0)
    ax = plots.scatter(2.165 + 2e-4 * rng.standard_normal(8), 0.754 + 3e-4 * rng.standard_normal(8)).axes[0]
    ticks, offset = _ticks(ax)
    assert offset == "" and all(t.startswith(("2.1", "0.7")) for t in ticks if t)


def test_intervals_are_drawn_as_the_95_percent_ellipse_and_fit_in_the_axes():
    interval = {"center": (2.165, 0.754), "std": (0.004, 0.003), "correlation": 0.8}
    ax = plots.scatter([2.165], [0.754], interval=interval).axes[0]
    (ellipse,) = [p for p in ax.patches if isinstance(p, Ellipse)]
    half_k = np.sqrt(plots.CHI2_2D_95) * 0.004
    assert ax.get_xlim()[0] <= 2.165 - half_k and ax.get_xlim()[1] >= 2.165 + half_k
    assert "95 % confidence region" in ellipse.get_label()
    assert ellipse.width > ellipse.height and 0 < ellipse.angle < 90  # positive correlation: tilted up


def test_convergence_names_the_unit_of_j_and_draws_the_target():
    history = np.geomspace(1.0, 0.05, 8)[:, None] * np.array([1.0, 1.3])
    ax = plots.convergence(history, np.full(2, 0.1), "itae").axes[0]
    assert "s²" in ax.get_ylabel() and "ITAE" in ax.get_ylabel()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["best J of each swarm (n=2)", "fit target J = 0.1"]
    assert all(float(t).is_integer() for t in ax.get_xticks())
    ax = plots.convergence(history, np.zeros(2)).axes[0]
    assert "no fit target" in ax.get_legend().get_texts()[1].get_text()


def test_positioning_draws_independent_trials_without_lines_on_integer_ticks():
    r = {"depth_mm": 30.0, "threshold_mm": 0.5, "direct_mm": np.array([0.2, 0.7, 0.4, 1.1, 0.3]),
         "compensated_mm": np.array([0.05, 0.1, 0.02, 0.2, 0.1]), "direct_coincidence": 0.6,
         "compensated_coincidence": 1.0}
    ax = plots.positioning_modes(r, ("direct", "nominal"), "direct puncture at 12.3 mm/s").axes[0]
    markers = [line for line in ax.get_lines() if line.get_marker() not in (None, "None", "")]
    assert len(markers) == 2 and all(line.get_linestyle() == "None" for line in markers)
    assert all(float(t).is_integer() for t in ax.get_xticks())
    assert "12.3 mm/s" in ax.get_title() and ax.get_ylabel() == "|axial deviation| (mm)"


def test_depth_says_what_its_error_bars_are_and_over_how_many():
    r = {"depth_mm": [50.0, 60.0], "direct_mean_mm": np.array([1.5, 1.9]), "direct_std_mm": np.array([0.2, 0.3]),
         "direct_mm": np.zeros((2, 5)), "compensated_mean_mm": np.array([0.2, 0.3]),
         "compensated_std_mm": np.array([0.05, 0.06]), "compensated_mm": np.zeros((2, 5))}
    ax = plots.depth_modes(r, ("direct", "nominal")).axes[0]
    assert "mean ± 1 SD" in ax.get_ylabel()
    assert all("n=5 per depth" in t.get_text() for t in ax.get_legend().get_texts())


def test_tissue_joins_each_estimate_to_its_own_truth_and_names_the_preset():
    r = {"tissue": "pig_kidney", "k_N_per_mm": [2.0, 2.3], "c_Ns_per_mm": [0.5, 0.6],
         "truth": {"k_N_per_mm": [2.01, 2.28], "c_Ns_per_mm": [0.55, 0.62]}}
    ax = plots.tissue(r).axes[0]
    assert "pig_kidney" in ax.get_title() and "repeats" not in ax.get_title()
    assert sum(len(line.get_xdata()) == 2 for line in ax.get_lines()) == 2  # truth -> estimate, per trial


def test_a_positive_parameters_region_is_drawn_in_log_space_and_stays_positive():
    interval = {"center": (2.165, 0.2), "std": (0.004, 0.3), "correlation": 0.3, "log": (True, True)}
    ax = plots.scatter([2.165], [0.2], interval=interval).axes[0]
    (region,) = [p for p in ax.patches if isinstance(p, plots.Polygon)]
    y = region.get_xy()[:, 1]
    assert y.min() > 0 and y.max() > 0.2 + 0.3  # a linear region would reach 0.2 − 2.45 × 0.3 < 0
    assert np.isclose(np.log(y.max()) - np.log(0.2), np.sqrt(plots.CHI2_2D_95) * 0.3 / 0.2, rtol=1e-3)
    assert "ln θ" in region.get_label() and ax.get_ylim()[0] < y.min()


def test_the_fit_marks_the_contact_and_gives_the_depth_below_the_surface():
    from axial_jax.data.reference import Reference

    x = np.linspace(0.0, 80.0, 50)
    force = np.clip(x - 20.0, 0, None) * 0.1
    fig = plots.fit(Reference(np.arange(50) * 0.1, x, force),
                    {"force_fit_N": force, "force_r2": 1.0, "force_rms_N": 0.0}, contact_mm=20.0)
    top = fig.axes[0]
    assert any("the tip meets the surface at x = 20 mm" in t.get_text() for t in top.get_legend().get_texts())
    fig.canvas.draw()
    [depth] = [a for a in top.child_axes if "depth below the surface" in a.get_xlabel()]
    ticks = {float(t.get_text().replace("−", "-")) for t in depth.get_xticklabels() if t.get_text()}
    assert 0.0 in ticks and 60.0 in ticks  # the 60 mm insertion reads as 0-60 mm deep, contact at 0


def test_the_grid_minimum_is_drawn_over_the_truth_with_its_values():
    from types import SimpleNamespace

    k, c = np.linspace(1.6, 3.2, 5), np.linspace(0.1, 2.0, 5)
    fitness = 1 + (k[None, :] - 2.0) ** 2 + (c[:, None] - 0.575) ** 2
    land = SimpleNamespace(k_N_per_mm=k, c_Ns_per_mm=c, fitness=fitness, minimum=(2.0, 0.575, 1.0))
    ax = plots.landscape(land, truth={"k_N_per_mm": 2.0, "c_Ns_per_mm": 0.575}).axes[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    minimum = lines["grid minimum (k 2 N/mm, c 0.575 N·s/mm)"]
    assert minimum.get_zorder() > lines["truth"].get_zorder() and minimum.get_markersize() > lines["truth"].get_markersize()


class _Cubic:
    """A fitted f(v) as velocity_fine reads it."""

    domain, degree, r2 = (10.0, 15.0), 2, 1.0

    def __call__(self, v):
        return 1.7 + 0.01 * (v - 12.5) ** 2


def test_the_velocity_optimum_says_its_spread_is_the_searches_not_an_uncertainty():
    from types import SimpleNamespace

    v = np.linspace(10, 15, 6)
    sweep = SimpleNamespace(velocity_mm_s=v, deviation_mm=_Cubic()(v), std_mm=np.full(6, 0.003),
                            runs_mm=np.ones((6, 5)))
    best = SimpleNamespace(velocity_mm_s=12.5, deviation_mm=1.7, velocity_std_mm_s=0.001,
                           searches_mm_s=np.full(10, 12.5))
    label = [t.get_text() for t in plots.velocity_fine(sweep, _Cubic(), best).axes[1].get_legend().get_texts()][-1]
    assert "±" not in label and "mean of 10 searches, SD 0.001 mm/s" in label
    assert "not the optimum's uncertainty" in label


def test_a_joint_fit_draws_one_panel_per_recording():
    from axial_jax.data.reference import Reference

    x = np.linspace(0, 10, 50)
    refs = [Reference(x, x, 0.1 * x * (1 + i)) for i in range(3)]
    fits = [{"force_fit_N": ref.force_N + 0.01, "force_r2": 0.99, "force_rms_N": 0.01} for ref in refs]
    fig = plots.fit(refs, fits, names=["run1", "run2", "run3"])
    tops = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in tops] == ["Recording run1", "Recording run2", "Recording run3"]
    assert len(fig.axes) == 6 and fig.axes[0].get_ylabel() == "axial force (N)"
