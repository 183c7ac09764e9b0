"""Figures in the spirit of the paper's (matplotlib; headless machines fall back to Agg)."""

import matplotlib.pyplot as plt
import numpy as np


def _label(name: str) -> str:
    """An axis label from a parameter name: 'k_N_per_mm' -> 'k (N/mm)'."""
    from axial_jax.report import unit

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


def convergence(history_fitness, target=None):
    """Best fitness against iteration, one line per swarm, with the fit target (Fig. 7a)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    it = np.arange(1, history_fitness.shape[0] + 1)
    ax.semilogy(it, history_fitness, lw=0.8, alpha=0.6)
    if target is not None:
        ax.axhline(float(np.min(target)), color="k", ls="--", lw=1, label=f"fit target {float(np.min(target)):.3g}")
        ax.legend(loc="best")
    ax.set_xlabel("iteration")
    ax.set_ylabel("best fitness J (s², N and mm scales)")
    ax.set_title(f"Convergence of {history_fitness.shape[1]} swarm(s)")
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
            ax.legend(loc="best")
        ax.set_ylabel(_label(name))
        _plain(ax)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("iteration")
    axes[0, 0].set_title("Best particle of each swarm")
    return fig


def scatter(k, c, truth=None, names=("k_N_per_mm", "c_Ns_per_mm"), title="Identified parameters",
            label="estimates"):
    """The swarms' estimates of two parameters around their mean (Fig. 7c)."""
    fig, ax = plt.subplots(figsize=(5, 4.5))
    ax.scatter(k, c, s=14, alpha=0.7, label=f"{label} (n={len(k)})", zorder=3)
    ax.scatter([np.mean(k)], [np.mean(c)], marker="x", s=80, color="r", label="mean", zorder=2)
    if truth and truth.get(names[0]) is not None and truth.get(names[1]) is not None:
        ax.scatter([truth[names[0]]], [truth[names[1]]], marker="+", s=120, color="k", label="truth", zorder=4)
    ax.set_xlabel(_label(names[0]))
    ax.set_ylabel(_label(names[1]))
    ax.set_title(title)
    _plain(ax)
    ax.tick_params(axis="x", labelrotation=30)
    ax.legend(loc="best")
    ax.grid(True, alpha=0.3)
    return fig


def fit(reference, fitted):
    """Recorded and fitted force against needle displacement, the residual below."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    x = reference.x_mm
    top.plot(x, reference.force_N, lw=0.8, color="0.4", label="recorded")
    top.plot(x, fitted["force_fit_N"], lw=1.2, color="C1",
             label=f"fitted twin (R² {fitted['force_r2']:.4f}, RMS {fitted['force_rms_N']:.3g} N)")
    top.set_ylabel("axial force (N)")
    top.legend(loc="best")
    top.set_title("Recorded and fitted force")
    bottom.plot(x, reference.force_N - fitted["force_fit_N"], lw=0.6, color="C0")
    bottom.axhline(0, color="k", lw=0.8)
    bottom.set_ylabel("residual (N)")
    bottom.set_xlabel("needle displacement x (mm)")
    for ax in (top, bottom):
        _plain(ax)
        ax.grid(True, alpha=0.3)
    return fig


def puncture(reference, title="Puncture"):
    """Force, displacement, deformation and target against time for one reference."""
    fig, axes = plt.subplots(4, 1, figsize=(7, 8), sharex=True)
    channels = (("x_mm", "needle x (mm)"), ("force_N", "axial force (N)"),
                ("deformation_mm", "deformation (mm)"), ("target_mm", "target (mm)"))
    for ax, (name, label) in zip(axes, channels):
        values = getattr(reference, name)
        if values is not None:
            ax.plot(reference.t_s, values, lw=1)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    axes[0].set_title(title)
    return fig


MODE_LABELS = {"direct": "direct", "nominal": "compensated, nominal k", "patient": "compensated, patient's k"}


def positioning_modes(r, modes):
    """|deviation| of each puncture against the threshold, one line per mode (Fig. 16)."""
    from axial_jax.experiments import ABS_KEY, PREFIX

    fig, ax = plt.subplots(figsize=(7, 4))
    for mode, marker in zip(modes, ("o-", "s-", "^-")):
        values = np.asarray(r[ABS_KEY[mode]])
        ax.plot(np.arange(1, len(values) + 1), values, marker, ms=4,
                label=f"{MODE_LABELS[mode]} ({100 * r[f'{PREFIX[mode]}_coincidence']:.0f} % coincide, n={len(values)})")
    ax.axhline(r["threshold_mm"], color="k", ls="--", lw=1, label=f"threshold {r['threshold_mm']:g} mm")
    ax.set_xlabel("puncture (patient-major where a cohort)")
    ax.set_ylabel("|axial deviation| (mm)")
    ax.set_title(f"Positioning at {r['depth_mm']:g} mm")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    return fig


def depth_modes(r, modes):
    """Mean |deviation| against depth, error bars one standard deviation over the punctures, per mode (Fig. 17)."""
    from axial_jax.experiments import ABS_KEY, PREFIX

    fig, ax = plt.subplots(figsize=(7, 4))
    for mode, marker in zip(modes, ("o-", "s-", "^-")):
        n = np.shape(r[ABS_KEY[mode]])[1]
        ax.errorbar(r["depth_mm"], r[f"{PREFIX[mode]}_mean_mm"], yerr=r[f"{PREFIX[mode]}_std_mm"], fmt=marker,
                    capsize=3, label=f"{MODE_LABELS[mode]} (n={n} per depth)")
    ax.set_xlabel("puncture depth (mm)")
    ax.set_ylabel("|axial deviation| (mm), mean ± 1 SD")
    ax.set_title("Axial deviation against depth")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    return fig


def close(figures):
    for fig in figures.values():
        plt.close(fig)
