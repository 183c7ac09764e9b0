"""Figures in the spirit of the paper's (matplotlib; headless machines fall back to Agg)."""

import matplotlib.pyplot as plt
import numpy as np


def convergence(history_fitness):
    """Best fitness against iteration, one line per repeat (Fig. 7a)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    it = np.arange(1, history_fitness.shape[0] + 1)
    ax.semilogy(it, history_fitness, lw=0.8, alpha=0.6)
    ax.set_xlabel("iteration")
    ax.set_ylabel("best fitness J")
    ax.set_title("Convergence of the adaptive PSO + Levy swarm")
    ax.grid(True, which="both", alpha=0.3)
    return fig


def trajectories(history_k, history_c, truth=None):
    """Best k and c against iteration, one line per repeat (Fig. 7b)."""
    fig, axes = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    it = np.arange(1, history_k.shape[0] + 1)
    for ax, values, label, key in ((axes[0], history_k, "k (N/mm)", "k_N_per_mm"),
                                   (axes[1], history_c, "c (N·s/mm)", "c_Ns_per_mm")):
        ax.plot(it, values, lw=0.8, alpha=0.6)
        if truth:
            ax.axhline(truth[key], color="k", ls="--", lw=1, label="truth")
            ax.legend(loc="best")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[1].set_xlabel("iteration")
    axes[0].set_title("Parameter trajectories of the best particle")
    return fig


def scatter(k, c, truth=None):
    """The repeats' (k, c) around their mean (Fig. 7c)."""
    fig, ax = plt.subplots(figsize=(5, 4.5))
    ax.scatter(k, c, s=12, alpha=0.7, label=f"repeats (n={len(k)})")
    ax.scatter([np.mean(k)], [np.mean(c)], marker="x", s=80, color="r", label="mean")
    if truth:
        ax.scatter([truth["k_N_per_mm"]], [truth["c_Ns_per_mm"]], marker="+", s=120, color="k", label="truth")
    ax.set_xlabel("k (N/mm)")
    ax.set_ylabel("c (N·s/mm)")
    ax.set_title("Identified parameters")
    ax.legend(loc="best")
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


def close(figures):
    for fig in figures.values():
        plt.close(fig)
