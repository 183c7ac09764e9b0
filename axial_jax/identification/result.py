"""An identification's result: every swarm's estimate and history, each reference's fit, its ``result.json``
entries and one-line summary, the fitted signals' CSV, and its result directory."""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from axial_jax.identification import joint as joint_lib
from axial_jax.identification.diagnostics import identifiability, recorded_noise
from axial_jax.model import parameters as params_lib
from axial_jax.optim import pso as pso_lib

AGREE = 0.05
"""A swarm agrees with its row's best when its fitness is within this fraction of the best's."""


def best_swarm(fitness, rows, row: int) -> int:
    """The swarm with the lowest ``fitness`` (n,) of those whose reference (``rows``, (n,)) is ``row``."""
    idx = np.flatnonzero(np.asarray(rows) == row)
    return int(idx[np.argmin(np.asarray(fitness)[idx])])


@dataclass
class Result:
    """Every swarm's estimate, the run's history and costs, and each reference's fit (mm·s·N).

    Swarm s identifies reference ``row[s]``; with one reference the swarms are its repeats.
    """

    parameters: params_lib.ParameterSet
    estimates: np.ndarray  # (n, S) best position of each swarm
    fitness: np.ndarray  # (n,)
    iterations: np.ndarray  # (n,) iterations until the swarm stopped
    stop_reason: list  # (n,) "fit_target", "stall" or "max_iterations"
    target: np.ndarray  # (n,) the fit target each swarm had
    row: np.ndarray  # (n,) the reference each swarm identified
    history_fitness: np.ndarray  # (I, n) best fitness after each iteration
    history: np.ndarray  # (I, n, S) best position after each iteration
    noise_floor: np.ndarray  # (rows,) expected fitness at the truth given each recording's noise
    force_only: bool
    rollout_steps: int
    wall_s: float
    compile_s: float
    warnings: list
    diagnostics_s: float = 0.0  # the fit and intervals after the swarm (not in wall_s)
    compile_ahead_s: float = 0.0  # the step's compile overlapping the recording (identify_recording; not in wall_s)
    uncertainty: list = None  # per row: {"std", "ci95", "correlation", "condition_number", "noise_std"}
    fits: list = None  # per row: {"force_r2", ...} and the fitted signals on the recording's samples
    references: list = None  # the recordings, one per row
    layout: joint_lib.Layout = None  # a joint fit's: which parameters each recording has its own
    restarts: np.ndarray = None  # (n,) how often each swarm was started afresh
    recording_files: list = None  # each recording's file, where it came from one (the CLI's)
    information: dict = None  # a joint fit's n_free, n_samples, AIC and BIC over every recording
    unsupported: list = field(default_factory=list)  # why the data cannot support the estimate (the summary says)
    context: dict = None  # what result.json records of the run: config, device, engine, scene, reference
    refined: np.ndarray = None  # (rows, S) each reference's (a joint fit's) best swarm refined by least squares
    refine: dict = None  # the refinement's swarms, least squares before and after, rounds and costs

    @property
    def names(self) -> tuple:
        return self.parameters.free

    def _column(self, array, name) -> np.ndarray:
        """A parameter's slice of ``array`` (…, S), or its fixed value where it was not identified."""
        if name in self.names:
            return array[..., self.names.index(name)].astype(float)
        return np.full(array.shape[:-1], self.parameters.value(name))

    def values(self, name) -> np.ndarray:
        """(n,) each swarm's value of a parameter (its fixed value if it was not identified)."""
        return self._column(self.estimates, name)

    @property
    def k_N_per_mm(self):
        return self.values("k_N_per_mm")

    @property
    def c_Ns_per_mm(self):
        return self.values("c_Ns_per_mm")

    @property
    def k_mean(self):
        return float(np.mean(self.k_N_per_mm))

    @property
    def c_mean(self):
        return float(np.mean(self.c_Ns_per_mm))

    @property
    def converged(self) -> np.ndarray:
        return np.array([r == "fit_target" for r in self.stop_reason])

    @property
    def history_k(self):
        return self._column(self.history, "k_N_per_mm")

    @property
    def history_c(self):
        return self._column(self.history, "c_Ns_per_mm")

    def best_swarm(self, row=0) -> int:
        """The swarm of a reference with the lowest fitness."""
        return best_swarm(self.fitness, self.row, row)

    def row_best(self, row=0) -> np.ndarray:
        """(S,) a reference's estimate: its best swarm's (lowest fitness; robust to a repeat stuck elsewhere), refined
        by least squares where the identification refines it (``refined``)."""
        return self.refined[row] if self.refined is not None else self.estimates[self.best_swarm(row)]

    def agreement(self, row=0) -> dict:
        """How many of a reference's swarms found the best's fitness, within :data:`AGREE` of it."""
        f = self.fitness[self.row == row]
        best = float(np.min(f))
        agreed = int(np.sum(f <= best + AGREE * abs(best)))
        return {"swarms": len(f), "agreed": agreed, "fitness_tolerance": AGREE}

    def stop_counts(self) -> dict:
        return {r: self.stop_reason.count(r) for r in pso_lib.STOP_REASONS[1:] if r in self.stop_reason}

    def __repr__(self):
        est = ", ".join(f"{n}={v:.4g}" for n, v in zip(self.names, self.estimates.mean(axis=0)))
        return f"identification.Result({len(self.fitness)} swarms: {est}; stops {self.stop_counts()})"

    def to_dict(self, truth: dict = None) -> dict:
        """The result as ``result.json`` holds it (mm·s·N keys); ``truth`` adds errors against a twin's truth."""
        names = self.parameters.free
        out = {}
        for name in ("k_N_per_mm", "c_Ns_per_mm"):
            v = self.values(name)
            out[name] = float(np.mean(v))
            out[name.replace("_N", "_std_N")] = float(np.std(v))
        rows = int(self.row.max()) + 1
        if rows == 1:
            table = identifiability(self, 0)
            for i, name in enumerate(names):
                table[name]["repeat_std"] = float(np.std(self.estimates[:, i]))
            own = self.layout.own if self.layout else ()  # a joint fit's are in its recordings
            out["parameters"] = {n: e for n, e in table.items() if n == params_lib.base_name(n) and n not in own}
            if self.fits and not self.layout:
                out["fit"] = _fit_entries(self.fits[0])
            if self.layout:
                out["fit"], out["recordings"] = dict(self.information or {}), self._recordings(table)
            if self.uncertainty:
                unc = self.uncertainty[0]
                out.update(condition_number=unc["condition_number"], noise_std=recorded_noise(self.references[0]))
            out["agreement"] = self.agreement(0)
        out.update(
            fitness_mean=float(np.mean(self.fitness)),
            restarts=[int(k) for k in self.restarts] if self.restarts is not None else None,
            converged_fraction=float(np.mean(self.converged)),
            stop_reasons=self.stop_counts(),
            noise_floor=self.noise_floor[0] if rows == 1 else self.noise_floor,
            fitness_over_noise_floor=float(np.min(self.fitness) / self.noise_floor[0])
            if rows == 1 and self.noise_floor[0] > 0 else None,
            repeats=[{**{n: float(v) for n, v in zip(names, x)}, "fitness": float(f), "iterations": int(i),
                      "converged": r == "fit_target", "stop_reason": r, "fit_target": float(t), "reference": int(w)}
                     for x, f, i, r, t, w in zip(self.estimates, self.fitness, self.iterations, self.stop_reason,
                                                 self.target, self.row)],
            force_only=self.force_only, unsupported=self.unsupported, warnings=self.warnings, wall_s=self.wall_s,
            compile_s=self.compile_s,
            diagnostics_s=self.diagnostics_s, compile_ahead_s=self.compile_ahead_s,
            rollout_steps=self.rollout_steps,
            rollout_steps_per_s=self.rollout_steps / max(self.wall_s - self.compile_s, 1e-9),
            parameter_set=self.parameters,
        )
        if self.refine:
            refined = self.refined if self.refined is not None else ()  # a polish after the finish starts from it
            out["refine"] = {**self.refine, "estimates": [dict(zip(names, map(float, x))) for x in refined]}
        if truth:
            errors = {n: 100 * (float(np.mean(self.values(n))) / truth[n] - 1) for n in names
                      if truth.get(n) not in (None, 0)}
            out["errors_percent"] = errors
            for name in ("k_N_per_mm", "c_Ns_per_mm"):
                if name in errors:
                    out[name.split("_")[0] + "_error_percent"] = errors[name]
        return out

    def names_of_recordings(self) -> list:
        """A name per recording: its file's stem, else its number from 1."""
        if self.recording_files:
            return [Path(f).stem for f in self.recording_files]
        return [str(r + 1) for r in range(len(self.references))]

    def _recordings(self, table) -> list:
        """A joint fit's per-recording entries: name, own parameters (value, interval) and fit."""
        files = self.recording_files or [None] * len(self.fits)
        return [{"recording": name, "file": file, "parameters": {n: table[params_lib.recording_name(n, r)] for n in self.layout.own},
                 "fit": _fit_entries(fit)}
                for r, (name, file, fit) in enumerate(zip(self.names_of_recordings(), files, self.fits))]

    def fit_csv(self, row: int = 0) -> str:
        """The best swarm's fitted signals beside the recorded ones, on the recording's samples; a joint fit's
        every recording, each row led by its name (column ``recording``)."""
        rows = range(len(self.references)) if self.layout else [row]
        lines = []
        for r in rows:
            ref, fit = self.references[r], self.fits[r]
            columns = {"t_s": ref.t_s, "x_mm": ref.x_mm, "force_N": ref.force_N, "force_fit_N": fit["force_fit_N"]}
            if ref.has_deformation:
                columns.update(deformation_mm=ref.deformation_mm, deformation_fit_mm=fit["deformation_fit_mm"])
            lead = [self.names_of_recordings()[r]] if self.layout else []
            lines = lines or [",".join((["recording"] if self.layout else []) + list(columns))]
            # t to 15 digits: a log's clock may run in 1e9 s, whose samples 9 digits would merge
            lines += [",".join(lead + [f"{t:.15g}"] + [f"{v:.9g}" for v in values])
                      for t, *values in zip(*columns.values())]
        return "\n".join(lines) + "\n"

    def save(self, out_dir, context: dict = None, truth: dict = None):
        """The result directory (:func:`axial_jax.output.results.save_identification`): result.json with the
        run's own ``context`` (configuration, device, engine, scene, reference) and ``context`` (the command
        line adds ``command``), history.npz, fit.csv and the figures."""
        from axial_jax.output import results

        results.save_identification(self, out_dir, {**(self.context or {}), **(context or {})}, truth)

    def summary(self) -> str:
        """One line: the estimates with their intervals, how the swarms stopped, the time."""
        table = identifiability(self, 0)
        parts = []
        for name in self.names:
            e = table[name]
            digits = _digits(*e["ci95"]) if e.get("ci95") else 4
            ci = f" [{e['ci95'][0]:.{digits}g}, {e['ci95'][1]:.{digits}g}]" if e.get("ci95") else ""
            parts.append(f"{name} = {e['value']:.{digits}g}{ci}")
        stops = ", ".join(f"{k} {v}" for k, v in self.stop_counts().items())
        agree = self.agreement(0)
        restarts = int(self.restarts.sum()) if self.restarts is not None else 0
        swarms = (f"{len(self.fitness)} swarm(s): {stops}" + (f", {restarts} restart(s)" if restarts else "")
                  + (f"; {agree['agreed']} of {agree['swarms']} agree with the best (J within "
                     f"{100 * AGREE:.0f} %)" if agree["swarms"] > 1 else "")
                  + (f"; least squares refined in {int(self.refine['rounds'][0])} round(s)" if self.refine else "")
                  + (f", the contacts moved {float(self.refine['contact_shift_mm'][0]):+.3g} mm alike to the "
                     "recordings' onsets" if self.refine and "contact_shift_mm" in self.refine else ""))
        fits = ""
        if self.layout and self.fits:
            fits = "; force R² " + ", ".join(f"{n} {f['force_r2']:.4f}" for n, f in
                                              zip(self.names_of_recordings(), self.fits))
        trust = f" (not supported: {'; '.join(self.unsupported)})" if self.unsupported else ""
        return f"{'; '.join(parts)} (95 % intervals){trust}{fits}; {swarms}; {self.wall_s:.1f} s"


def _fit_entries(fit: dict) -> dict:
    """A fit's numbers for result.json (its R², RMS, information criteria), not its fitted signals."""
    return {k: v for k, v in fit.items() if not k.endswith(("fit_N", "fit_mm"))}


def _digits(lo, hi, least=4, most=8) -> int:
    """Significant digits that tell an interval's ends apart (at least ``least``, at most ``most``)."""
    digits = least
    while digits < most and f"{lo:.{digits}g}" == f"{hi:.{digits}g}":
        digits += 1
    return digits

