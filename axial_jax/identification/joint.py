"""A joint fit of several recordings of one tissue: its parameters shared, each recording its own rig.

The swarm searches one vector: the shared (tissue) parameters once, then every recording's
own copy of the per-recording ones (``contact_mm[1]``, ``force_bias_N[1]``, ``contact_mm[2]``, …;
:func:`axial_jax.model.parameters.recording_name`). A candidate is one rollout per recording,
driven by that recording's motion with its own copies, and its fitness is the sum of the
recordings': recordings × particles × swarms rollouts per iteration, one batched job. The
Gauss–Newton intervals stack every recording's residuals, each sensor of each recording
with its own noise.
"""

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax.engines import rollout
from axial_jax.errors import InputError
from axial_jax.model import parameters as params_lib
from axial_jax.optim import uncertainty


@dataclass(frozen=True)
class Layout:
    """Where each recording's free parameters lie in the joint vector (hashable: part of the compiled step).

    Attributes:
      free: the free parameters of one recording (its :class:`~axial_jax.model.parameters.ParameterSet`).
      own: those fitted per recording; the others are shared.
      rows: the number of recordings.
    """

    free: tuple
    own: tuple
    rows: int

    @property
    def shared(self) -> tuple:
        return tuple(n for n in self.free if n not in self.own)

    @property
    def names(self) -> tuple:
        """The joint vector's names: the shared ones, then each recording's own copies."""
        return self.shared + tuple(params_lib.recording_name(n, r) for r in range(self.rows) for n in self.own)

    def index(self) -> np.ndarray:
        """(rows, S): the joint position of recording r's parameter i."""
        names = self.names
        return np.array([[names.index(n if n in self.shared else params_lib.recording_name(n, r))
                          for n in self.free] for r in range(self.rows)])

    def split(self, theta) -> np.ndarray:
        """(…, rows, S) each recording's parameter values from joint values (…, J)."""
        return np.asarray(theta)[..., self.index()]


def layout(pset: params_lib.ParameterSet, per_recording, rows: int) -> Layout:
    """The layout of ``rows`` recordings whose free offsets and ``per_recording`` names are their own."""
    per_recording = tuple(per_recording)
    for name in per_recording:
        if name not in pset.free:
            raise InputError(f"--per-recording names {name!r}, which is not identified (add it to --fit)")
    own = tuple(n for n in pset.free if n in params_lib.OFFSETS or n in per_recording)
    return Layout(pset.free, own, rows)


def joint_set(pset: params_lib.ParameterSet, lay: Layout, own_boxes: dict = None) -> params_lib.ParameterSet:
    """The joint vector as a parameter set: each copy with its parameter's box and scale, or the box
    ``own_boxes`` gives that copy (a recording's own contact or tare, read from it), and its nominal value: its
    own box's centre, or its parameter's."""
    where = {n: i for i, n in enumerate(pset.free)}
    base = [where[params_lib.base_name(n)] for n in lay.names]
    pick = lambda values: tuple(values[i] for i in base)
    own = own_boxes or {}
    lower = tuple(own[n][0] if n in own else lo for n, lo in zip(lay.names, pick(pset.lower)))
    upper = tuple(own[n][1] if n in own else hi for n, hi in zip(lay.names, pick(pset.upper)))
    values = dict(pset.values)
    copies = {n: 0.5 * sum(own[n]) if n in own else values[params_lib.base_name(n)]
              for n in lay.names if n not in values}
    return params_lib.ParameterSet(lay.names, lower, upper, pick(pset.log), tuple(sorted({**values, **copies}.items())),
                                   pset.gap_mm)


def row_boxes(search: params_lib.ParameterSet, lay: Layout, dtype) -> params_lib.Box:
    """Each recording's box (rows, S) in the joint vector's: its own copies' boxes and the shared ones."""
    box, index = search.box(dtype), lay.index()
    return params_lib.Box(*(field[index] for field in box))


@dataclass(frozen=True)
class JointFitness:
    """Joint unit-cube candidates (N, J), every recording's scan inputs (rows, …), base params, each
    recording's box (:func:`row_boxes`) -> (N,) the sum over the recordings of each one's fitness."""

    one: rollout.CandidateFitness
    layout: Layout

    def __call__(self, candidates, xs, base, box):
        per = jnp.moveaxis(candidates[:, self.layout.index()], 1, 0)  # (rows, N, S)
        return jax.vmap(self.one, in_axes=(0, 0, None, 0))(per, xs, base, box).sum(axis=0)


def intervals(engine, references, pset: params_lib.ParameterSet, lay: Layout, base, objective, theta) -> dict:
    """The joint parameters' standard deviations, 95 % intervals and correlations at joint ``theta`` (J,),
    from every recording's residuals (:func:`axial_jax.optim.uncertainty.summary`); ``noise_std_rows``
    holds each recording's noise."""
    per, index = lay.split(theta), lay.index()
    rs, jacs, groups = [], [], []
    for r, ref in enumerate(references):
        res, jac, group = uncertainty.residuals(engine, ref.signals(engine.scene.dt), per[r][None], objective, base,
                                                pset)
        full = np.zeros(jac.shape[:2] + (len(lay.names),))
        full[..., index[r]] = jac
        rs.append(res)
        jacs.append(full)
        groups.append(group + 2 * r)
    return uncertainty.summary(np.concatenate(rs, axis=1), np.concatenate(jacs, axis=1), np.concatenate(groups),
                               theta, joint_set(pset, lay), objective)
