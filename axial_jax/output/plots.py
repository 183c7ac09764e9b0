"""Figures in the spirit of the paper's (matplotlib; headless machines fall back to Agg).

Every axis names its unit (mm·s·N), every error bar says what it is and over how
many, ticks are plain values (no offset notation), and each title says what was run.
"""

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Ellipse, Polygon
from matplotlib.ticker import FuncFormatter, MaxNLocator, NullFormatter

from axial_jax.model import parameters as params_lib
from axial_jax.output.report import MODE_NAMES

CHI2_2D_95 = 5.991
"""χ² quantile of 2 degrees of freedom at 95 %: the joint confidence region of two parameters."""

J_UNITS = {"itae": "ITAE, s²", "iae": "IAE, s", "ise": "ISE, s"}
"""The fitness's unit by objective: ∫ (t·) |error| dt of errors scaled by 1 N and 1 mm."""


def _label(name: str) -> str:
    """An axis label from a parameter name: 'k_N_per_mm' -> 'k (N/mm)'."""
    from axial_jax.output.report import unit

    u = unit(name)
    for suffix in ("_N_per_mm", "_Ns_per_mm", "_per_mm", "_mm", "_N"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    return f"{name} ({u})" if u else name


def _plain(ax):
    """No offset or scientific notation on the axes: ticks a reader can read as values."""
    for axis in (ax.xaxis, ax.yaxis):
        fmt = axis.get_major_formatter()
        if hasattr(fmt, "set_useOffset"):
            fmt.set_useOffset(False)
            fmt.set_scientific(False)


def _plain_log(axis, lo, hi):
    """Plain numbers on a log axis (0.5, not 5×10⁻¹); minor ticks labelled at 2 and 5 over up to three decades,
    all of them within one."""
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    some = FuncFormatter(lambda v, _: f"{v:g}" if round(v / 10 ** np.floor(np.log10(v)), 6) in (2, 5) else "")
    axis.set_major_formatter(plain)
    axis.set_minor_formatter(plain if hi < 10 * lo else some if hi < 1e3 * lo else NullFormatter())


def _count_axis(axis):
    """Integer ticks only (iterations, punctures)."""
    axis.set_major_locator(MaxNLocator(integer=True))


def convergence(history_fitness, target=None, objective=None, title=None):
    """Best fitness against iteration, one line per swarm, with the fit target (Fig. 7a).

    ``objective`` (``"itae"``, ``"iae"``, ``"ise"``) names J's unit; ``target`` is each swarm's fit target.
    """
    fig, ax = plt.subplots(figsize=(6, 4))
    history_fitness = np.asarray(history_fitness, float)
    it = np.arange(1, history_fitness.shape[0] + 1)
    n = history_fitness.shape[1]
    lines = ax.semilogy(it, history_fitness, lw=0.9, alpha=0.7)
    lines[0].set_label(f"best J of each swarm (n={n})")
    goal = None if target is None else float(np.min(target))
    if goal is not None and goal > 0:
        ax.axhline(goal, color="k", ls="--", lw=1, label=f"fit target J = {goal:.3g}")
    else:
        ax.plot([], [], " ", label="no fit target: the stall rule or the cap stops a swarm")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("iteration")
    unit = J_UNITS.get(objective, "s² for ITAE, s for IAE and ISE")
    ax.set_ylabel(f"best fitness J ({unit})")
    ax.set_title(title or f"Convergence of {n} swarm{'s' if n > 1 else ''}")
    _count_axis(ax.xaxis)
    finite = history_fitness[np.isfinite(history_fitness) & (history_fitness > 0)]
    if finite.size:
        _plain_log(ax.yaxis, finite.min(), finite.max())
    ax.grid(True, which="both", alpha=0.3)
    return fig


def trajectories(names, history, truth=None):
    """Each free parameter's best value against iteration, one line per swarm (Fig. 7b)."""
    fig, axes = plt.subplots(len(names), 1, figsize=(6, 1.2 + 1.9 * len(names)), sharex=True, squeeze=False)
    it = np.arange(1, history.shape[0] + 1)
    for i, (ax, name) in enumerate(zip(axes[:, 0], names)):
        ax.plot(it, history[:, :, i], lw=0.8, alpha=0.6)
        if truth and truth.get(name) is not None:
            ax.axhline(truth[name], color="k", ls="--", lw=1, label="truth")
            ax.legend(loc="best", fontsize=8)
        ax.set_ylabel(_label(name))
        _plain(ax)
        ax.grid(True, alpha=0.3)
    _count_axis(axes[-1, 0].xaxis)
    axes[-1, 0].set_xlabel("iteration")
    axes[0, 0].set_title(f"Best particle of each of {history.shape[1]} swarm(s)")
    return fig


def _ellipse(ax, interval, names):
    """The 95 % joint confidence region of two parameters: {"center", "std" (2,), "correlation", "log" (2,)}.

    A parameter positive by physics ("log" true) has its region in ln θ (σ_lnθ = σ/θ), mapped back, so it
    never crosses zero; its label gives the extents, so a region too small to see is still read.
    Returns the region's (low, high) along x and along y.
    """
    center = np.asarray(interval["center"], float)
    log = np.asarray(interval.get("log", (False, False)), bool) & (center > 0)
    sx, sy = np.asarray(interval["std"], float) / np.where(log, center, 1.0)
    r = float(interval["correlation"])
    cov = np.array([[sx * sx, r * sx * sy], [r * sx * sy, sy * sy]])
    middle = np.where(log, np.log(np.where(log, center, 1.0)), center)
    half = np.sqrt(CHI2_2D_95 * np.diag(cov))  # half-extents along x and y, in the region's coordinates
    extents = [tuple(np.exp(m + s * h) if g else m + s * h for s in (-1, 1)) for m, h, g in zip(middle, half, log)]
    (x, ux), (y, uy) = (_label(n).rstrip(")").split(" (") if "(" in _label(n) else (n, "") for n in names)
    text = [f"{n} ±{h:.2g} {u}" if not g else f"{n} [{lo:.3g}, {hi:.3g}] {u}"
            for n, u, h, g, (lo, hi) in ((x, ux, half[0], log[0], extents[0]), (y, uy, half[1], log[1], extents[1]))]
    label = f"95 % confidence region (Gauss–Newton{', ln θ' if log.any() else ''}):\n{text[0]}, {text[1]}"
    values, vectors = np.linalg.eigh(cov)
    if not log.any():
        minor, major = 2 * np.sqrt(CHI2_2D_95 * np.maximum(values, 0.0))  # eigh: ascending
        angle = np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1])) % 180
        ax.add_patch(Ellipse(center, major, minor, angle=angle, fill=False, color="C2", lw=1.5, label=label))
        return extents
    turn = np.linspace(0, 2 * np.pi, 181)
    circle = np.stack([np.cos(turn), np.sin(turn)])
    points = middle[:, None] + vectors @ (np.sqrt(CHI2_2D_95 * np.maximum(values, 0.0))[:, None] * circle)
    points = np.where(log[:, None], np.exp(points), points)
    ax.add_patch(Polygon(points.T, closed=True, fill=False, color="C2", lw=1.5, label=label))
    return extents


def _span(ax, x, y, half_min):
    """Limits that hold every point with at least ``half_min`` (x, y) on each side of their middle."""
    for values, half, setter in ((x, half_min[0], ax.set_xlim), (y, half_min[1], ax.set_ylim)):
        lo, hi = float(np.min(values)), float(np.max(values))
        mid, half = (lo + hi) / 2, max((hi - lo) / 2 * 1.15, half)
        setter(mid - half, mid + half)


def scatter(k, c, truth=None, names=("k_N_per_mm", "c_Ns_per_mm"), title="Identified parameters",
            label="estimates", interval=None):
    """The swarms' estimates of two parameters, their mean, the truth and the 95 % region (Fig. 7c).

    ``interval`` ({"center": (x, y), "std": (sx, sy), "correlation": r, "log": (bool, bool)}, Gauss–Newton
    at the estimate) adds the joint 95 % confidence region where it is finite, in ln θ for a positive
    parameter ("log").
    """
    k, c = np.atleast_1d(np.asarray(k, float)), np.atleast_1d(np.asarray(c, float))
    fig, ax = plt.subplots(figsize=(5.4, 4.8))
    ax.scatter(k, c, s=18, alpha=0.75, label=f"{label} (n={len(k)})", zorder=3)
    xs, ys = list(k), list(c)
    if len(k) > 1:
        ax.scatter([np.mean(k)], [np.mean(c)], marker="x", s=70, color="r", lw=1.5, label="mean", zorder=4)
    if truth and truth.get(names[0]) is not None and truth.get(names[1]) is not None:
        ax.scatter([truth[names[0]]], [truth[names[1]]], marker="+", s=140, color="k", lw=1.5, label="truth",
                   zorder=5)
        xs.append(truth[names[0]])
        ys.append(truth[names[1]])
    finite = interval is not None and np.all(np.isfinite([*interval["center"], *interval["std"],
                                                          interval["correlation"]]))
    if finite:  # an undetermined parameter has no finite interval to draw
        x_ends, y_ends = _ellipse(ax, interval, names)
        xs += list(x_ends)
        ys += list(y_ends)
    # a lone point (or a tight cluster) still gets an axis of readable width: ±0.1 % of its value
    _span(ax, xs, ys, (1e-3 * max(abs(np.mean(k)), 1e-9), 1e-3 * max(abs(np.mean(c)), 1e-9)))
    ax.set_xlabel(_label(names[0]))
    ax.set_ylabel(_label(names[1]))
    ax.set_title(title)
    ax.xaxis.set_major_locator(MaxNLocator(5))
    _plain(ax)
    ax.tick_params(axis="x", labelrotation=30)
    _legend_below(ax, offset=-0.22)
    ax.grid(True, alpha=0.3)
    return fig


def tissue(r):
    """Each trial's identified (k, c) joined to its own drawn truth (Fig. 14): ``identify --tissue``'s record."""
    k, c = np.asarray(r["k_N_per_mm"], float), np.asarray(r["c_Ns_per_mm"], float)
    tk, tc = np.asarray(r["truth"]["k_N_per_mm"], float), np.asarray(r["truth"]["c_Ns_per_mm"], float)
    fig, ax = plt.subplots(figsize=(5.6, 4.8))
    for x0, y0, x1, y1 in zip(tk, tc, k, c):
        ax.plot([x0, x1], [y0, y1], color="0.6", lw=0.8, zorder=1)
    ax.scatter(tk, tc, marker="+", s=70, color="k", lw=1.2, label="each trial's drawn truth", zorder=2)
    ax.scatter(k, c, s=18, color="C0", label=f"its identification (n={len(k)})", zorder=3)
    ax.scatter([np.mean(k)], [np.mean(c)], marker="x", s=70, color="r", lw=1.5, label="mean identified", zorder=4)
    ax.set_xlabel(_label("k_N_per_mm"))
    ax.set_ylabel(_label("c_Ns_per_mm"))
    ax.set_title(f"Tissue preset {r['tissue']}: {len(k)} identifications,\neach against its own drawn tissue",
                 fontsize=11)
    _plain(ax)
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    return fig


def fit(reference, fitted, contact_mm=None, names=None):
    """Recorded and fitted force against the recorded needle position, the residual below; with ``contact_mm``
    (where the tip meets the surface) the contact marked and the insertion depth on top. Given lists of
    references, fits and contacts (a joint fit's), one column of panels per recording, titled by ``names``."""
    several = isinstance(reference, (list, tuple))
    refs, fits = (list(reference), list(fitted)) if several else ([reference], [fitted])
    contacts = list(contact_mm) if several and contact_mm is not None else [contact_mm] * len(refs)
    fig, axes = plt.subplots(2, len(refs), figsize=(7 if len(refs) == 1 else 4.6 * len(refs), 5.5), sharex="col",
                             gridspec_kw={"height_ratios": [3, 1]}, squeeze=False)
    for i, (ref, one, contact) in enumerate(zip(refs, fits, contacts)):
        top, bottom = axes[:, i]
        x = ref.x_mm
        if contact is not None:
            for ax in (top, bottom):
                ax.axvline(contact, color="k", ls=":", lw=1,
                           label=f"contact: the tip meets the surface at x = {contact:.3g} mm" if ax is top else None)
            depth = top.secondary_xaxis("top", functions=(lambda v, c=contact: v - c, lambda d, c=contact: d + c))
            depth.set_xlabel("insertion depth below the surface (mm)")
        top.plot(x, ref.force_N, lw=0.8, color="0.4", label=f"recorded ({len(x)} samples)")
        top.plot(x, one["force_fit_N"], lw=1.2, color="C1",
                 label=f"fitted twin (R² {one['force_r2']:.4f}, RMS {one['force_rms_N']:.3g} N)")
        top.legend(loc="best", fontsize=8)
        top.set_title("Recorded and fitted force" if names is None else f"Recording {names[i]}")
        bottom.plot(x, ref.force_N - one["force_fit_N"], lw=0.6, color="C0")
        bottom.axhline(0, color="k", lw=0.8)
        bottom.set_xlabel("needle position x as recorded (mm)")
        for ax in (top, bottom):
            _plain(ax)
            ax.grid(True, alpha=0.3)
    axes[0, 0].set_ylabel("axial force (N)")
    axes[1, 0].set_ylabel("residual (N)")
    return fig


def landscape(land, truth=None, estimate=None, title="Fitness landscape"):
    """Filled contours of log10 fitness over a :class:`~axial_jax.identification.landscape.Landscape` grid, with the grid
    minimum (and truth, estimate) marked."""
    fig, ax = plt.subplots(figsize=(6, 4.8))
    finite = np.isfinite(land.fitness) & (land.fitness > 0)
    floor = land.fitness[finite].min() if finite.any() else 1.0
    level = np.log10(np.where(finite, land.fitness, np.nan).clip(floor))
    cs = ax.contourf(land.k_N_per_mm, land.c_Ns_per_mm, level, levels=30, cmap="viridis")
    fig.colorbar(cs, ax=ax, label="log10 fitness J")
    k, c, _ = land.minimum
    if truth:
        ax.plot([truth["k_N_per_mm"]], [truth["c_Ns_per_mm"]], "w+", ms=10, mew=1.5, label="truth", zorder=3)
    if estimate is not None:
        ax.plot([estimate[0]], [estimate[1]], "o", mfc="none", mec="w", ms=9, label="estimate", zorder=3)
    ax.plot([k], [c], "s", mfc="none", mec="r", ms=13, mew=2, zorder=4,  # drawn last: visible on the truth
            label=f"grid minimum (k {k:.4g} N/mm, c {c:.4g} N·s/mm)")
    ax.set_xlabel("k (N/mm)")
    ax.set_ylabel("c (N·s/mm)")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    return fig


def identification(result, truth=None, objective=None) -> dict:
    """An identification's figures by file name (:class:`~axial_jax.identification.result.Result`): Fig. 7's
    convergence, trajectories and scatter (with one reference's Gauss–Newton interval) and, for one
    reference or a joint fit of several, the fit (a panel per recording); ``objective`` names J's unit."""
    one = int(result.row.max()) == 0
    figures = {"convergence.png": convergence(result.history_fitness, result.target, objective),
               "trajectories.png": trajectories(result.names, result.history, truth)}
    if len(result.names) >= 2:
        unc = result.uncertainty[0] if result.uncertainty and one else None
        interval = None if unc is None else {"center": result.row_best(0)[:2], "std": unc["std"][:2],
                                             "correlation": unc["correlation"][0][1],
                                             "log": [params_lib.base_name(n) not in params_lib.OFFSETS
                                                     for n in result.names[:2]]}
        figures["scatter.png"] = scatter(result.estimates[:, 0], result.estimates[:, 1], truth,
                                         names=result.names[:2], interval=interval)
    if result.fits and result.references and (result.layout or one):
        best, names = result.row_best(0), result.names

        def contact(r):
            name = params_lib.recording_name("contact_mm", r) if result.layout else "contact_mm"
            return float(best[names.index(name)]) if name in names else float(result.parameters.value("contact_mm"))

        if result.layout:
            figures["fit.png"] = fit(result.references, result.fits, [contact(r) for r in range(len(result.references))],
                                     result.names_of_recordings())
        else:
            figures["fit.png"] = fit(result.references[0], result.fits[0], contact(0))
    return figures


MODE_LABELS = {"direct": "direct", "nominal": "compensated, nominal k", "patient": "compensated, patient's k"}
MARKERS = ("o", "s", "^")


def positioning_modes(r, modes, subtitle=""):
    """|deviation| of each puncture against the threshold, one marker set per mode (Fig. 16).

    The punctures are independent trials: markers, no joining lines.
    """
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    width = 0.5 / max(len(modes), 1)
    for i, (mode, marker) in enumerate(zip(modes, MARKERS)):
        prefix, key = MODE_NAMES[mode]
        values = np.asarray(r[key])
        x = np.arange(1, len(values) + 1) + (i - (len(modes) - 1) / 2) * width
        ax.plot(x, values, marker, ls="none", ms=5,
                label=f"{MODE_LABELS[mode]}: {100 * r[f'{prefix}_coincidence']:.0f} % within (n={len(values)})")
    ax.axhline(r["threshold_mm"], color="k", ls="--", lw=1, label=f"threshold {r['threshold_mm']:g} mm")
    ax.set_xlabel("puncture (trial number" + (", patient-major)" if "patient" in modes else ")"))
    ax.set_ylabel("|axial deviation| (mm)")
    ax.set_title(f"Positioning at {r['depth_mm']:g} mm" + (f"\n{subtitle}" if subtitle else ""), fontsize=10)
    _count_axis(ax.xaxis)
    ax.set_ylim(bottom=0)
    _legend_below(ax)
    ax.grid(True, alpha=0.3)
    return fig


def _legend_below(ax, offset=-0.16):
    """The legend under the axes, where it covers no data."""
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, offset), ncol=2, fontsize=8, frameon=False)


def depth_modes(r, modes, subtitle=""):
    """Mean |deviation| against depth, error bars ± 1 standard deviation over the punctures, per mode (Fig. 17)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for mode, marker in zip(modes, MARKERS):
        prefix, key = MODE_NAMES[mode]
        n = np.shape(r[key])[1]
        ax.errorbar(r["depth_mm"], r[f"{prefix}_mean_mm"], yerr=r[f"{prefix}_std_mm"],
                    fmt=f"{marker}-", capsize=3, label=f"{MODE_LABELS[mode]} (n={n} per depth)")
    ax.set_xticks(r["depth_mm"])
    ax.set_xlabel("puncture depth (mm)")
    ax.set_ylabel("|axial deviation| (mm)\nmean ± 1 SD over the punctures")
    ax.set_title("Axial deviation against depth" + (f"\n{subtitle}" if subtitle else ""), fontsize=10)
    ax.set_ylim(bottom=0)
    _legend_below(ax)
    ax.grid(True, alpha=0.3)
    return fig


def _what(setup, tissue, k_N_per_mm, cohort) -> str:
    """A figure's subtitle: the puncture, the trials and the controller's k."""
    motion = "rotation" if setup.rotation else "direct"
    who = f"{cohort.patients} patients × {cohort.compensated} needles" if cohort else f"{tissue} trials"
    return (f"{motion} puncture at {setup.velocity_mm_s:g} mm/s, read {setup.dwell_s:g} s after the stop; "
            f"{who}; nominal k {k_N_per_mm:g} N/mm")


def compensation(result) -> dict:
    """Fig. 16 (``positioning.png``) and Fig. 17 (``depth.png``) of the experiments a
    :class:`~axial_jax.control.compensated.Compensated` ran."""
    tissue, k = result.trial_config.tissue, result.nominal["k_N_per_mm"]
    figures = {}
    if result.positioning is not None:
        figures["positioning.png"] = positioning_modes(
            result.positioning, result.modes, _what(result.positioning_config, tissue, k, result.cohort))
    if result.depth is not None:
        figures["depth.png"] = depth_modes(result.depth, result.modes,
                                           _what(result.depth_config, tissue, k, result.cohort))
    return figures


def velocity_coarse(sweep, depth_mm):
    """Deviation against velocity, mean ± 1 SD over each velocity's runs (Fig. 10)."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    n = np.shape(sweep.runs_mm)[1]
    ax.errorbar(sweep.velocity_mm_s, sweep.deviation_mm, yerr=sweep.std_mm, marker="o", capsize=3,
                label=f"mean ± 1 SD of {n} runs per velocity")
    ax.set_xlabel("puncture velocity (mm/s)")
    ax.set_ylabel("axial deviation (mm)")
    ax.set_title(f"Influence of puncture velocity: twin, direct puncture to {depth_mm:g} mm")
    ax.legend(loc="best", fontsize=8)
    _plain(ax)
    ax.grid(True, alpha=0.3)
    return fig


def velocity_fine(sweep, fit, best, where=""):
    """(a) the fine sweep's group means, (b) the fitted f(v) and its minimum (Fig. 11)."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    n = np.sum(np.isfinite(np.asarray(sweep.runs_mm)), axis=1)
    runs = f"{n.min()}" if n.min() == n.max() else f"{n.min()}-{n.max()}"
    a.errorbar(sweep.velocity_mm_s, sweep.deviation_mm, yerr=sweep.std_mm, fmt="o", ms=3, lw=0.8, capsize=2,
               label=f"group mean ± 1 SD of {runs} runs")
    a.set_title(f"(a) {len(sweep.velocity_mm_s)} velocity groups")
    a.legend(loc="best", fontsize=8)
    v = np.linspace(*fit.domain, 400)
    b.plot(sweep.velocity_mm_s, sweep.deviation_mm, "o", ms=3, alpha=0.5, label="group means")
    b.plot(v, fit(v), lw=1.5, label=f"degree-{fit.degree} fit f(v), R² = {fit.r2:.4f}")
    searches = len(best.searches_mm_s)
    b.plot([best.velocity_mm_s], [best.deviation_mm], "r*", ms=12,
           label=f"CS-PSO minimum of f: {best.velocity_mm_s:.3f} mm/s\n(mean of {searches} searches, SD "
                 f"{best.velocity_std_mm_s:.3f} mm/s:\nthe searches' spread, not the optimum's uncertainty)")
    b.set_title("(b) fitted f(v) and its minimum")
    b.legend(loc="best", fontsize=8)
    for ax in (a, b):
        ax.set_xlabel("puncture velocity (mm/s)")
        _plain(ax)
        ax.grid(True, alpha=0.3)
    a.set_ylabel("axial deviation (mm)")
    if where:
        fig.suptitle(f"Fine velocity sweep: {where}")
    return fig


def velocity_surface(r):
    """The fitted deviation over depth and velocity, with each depth's optimum (Fig. 12)."""
    fig = plt.figure(figsize=(7, 5))
    ax = fig.add_subplot(projection="3d")
    v = np.linspace(*r.surface[0][1].domain, 60)
    depth = np.asarray(r.surface_depths_mm)
    dev = np.stack([f(v) for _, f, _ in r.surface])
    V, D = np.meshgrid(v, depth)
    ax.plot_surface(V, D, dev, cmap="viridis", alpha=0.8)
    ax.plot([o.velocity_mm_s for _, _, o in r.surface], depth, [o.deviation_mm for _, _, o in r.surface],
            "r*-", ms=8, label="CS-PSO optimum per depth")
    ax.set_xlabel("velocity (mm/s)")
    ax.set_ylabel("depth (mm)")
    ax.set_zlabel("axial deviation (mm)")
    ax.set_title(f"Depth-velocity surface: fitted f(v) at {len(depth)} depths, twin, direct puncture")
    ax.legend(loc="upper left", fontsize=8)
    return fig


def velocity(result) -> dict:
    """Fig. 11 (``velocity_fine.png``) of a :class:`~axial_jax.velocity.study.StudyResult` and, on the twin,
    Fig. 10 and Fig. 12."""
    where = "measured data" if result.coarse is None else f"twin, direct puncture to {result.study.depth_mm:g} mm"
    figures = {"velocity_fine.png": velocity_fine(result.fine, result.fit, result.optimum, where)}
    if result.coarse is not None:
        figures["velocity_coarse.png"] = velocity_coarse(result.coarse, result.study.depth_mm)
    if result.surface is not None and result.surface.surface:
        figures["velocity_surface.png"] = velocity_surface(result.surface)
    return figures


def close(figures):
    """Close figures by file name (they hold their memory until closed)."""
    for fig in figures.values():
        plt.close(fig)
