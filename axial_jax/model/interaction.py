"""Needle-tissue interaction along the puncture axis (paper Figs. 1-3, Eqs. 3-5).

Computed in the simulation loop each step from the needle's and tissue's state:

1. extrusion: the tip presses the surface through a local tip stiffness; the
   tissue (Kelvin joint) is pushed. The surface ruptures when the tip force
   reaches the puncture force.
2. puncture: the tip force is capped at the cutting force (the tissue ahead of
   the tip yields, elasto-plastically), and LuGre friction acts along the
   inserted length.
3. stop: with no relative motion the same elements hold statically: the tip
   force stays below the cutting force and the bristles carry up to about
   ``Fs·l``; the tissue relaxes only as far as they let it.

The tip element is ``F_tip = k_tip·u·φ(b·u)`` with ``φ(x) = (eˣ − 1)/x`` (the
exponential law ``k_tip/b·(e^(b·u) − 1)``; b = 0 is the linear law ``k_tip·u``) or, for
the quadratic law, ``φ(x) = 1 + x/2`` (``k_tip·u + k_tip·b/2·u²``, Okamura's polynomial:
the exponential's first two terms, the same slope k_tip and curvature k_tip·b at contact),
with compression u clipped to ``[0, u(F_yield)]`` (F_yield = puncture force before
rupture, cutting force after): one mechanism for the extrusion force ramp, the
force drop at rupture, steady cutting and the static hold at the stop.

Internal layers: past the next layer's depth ``d`` below the (moving) surface, the
tip indents that layer, along the layer's own tip law (its stiffness and stiffening,
the tip's by default): the compression, measured along that law, may grow to
``u_L(F_cut) + (depth − d)``, so the tip force climbs again from the cutting level,
continuously in d (its derivative in d is the layer's ramp); once it reaches the
layer's rupture force the layer ruptures and the yield falls back to the cutting
force (a force drop, as at the capsule). The carried compression keeps the law it is
measured along; where the law changes (into a layer, out of it) it is carried over
at the same tip force, so with a layer on the tip's law nothing changes at all. A layer
may be given by the depth at which it ruptures instead of its stiffness: its stiffness
is then the one whose curve from the cutting level reaches the rupture force over that
span (:func:`layer_stiffness`), which a recording shows far more sharply than a slope.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import units
from axial_jax.model import friction

LAYER_FIELDS = ("layer_depth", "layer_force", "layer_stiffness", "layer_stiffening", "layer_rupture")
"""Params fields with a trailing layer axis (L,)."""


class Params(NamedTuple):
    """Per-rollout physical parameters in SI (each leaf a scalar or a batch vector)."""

    k: jnp.ndarray  # Kelvin stiffness, N/m
    c: jnp.ndarray  # Kelvin damping, N·s/m
    puncture_force: jnp.ndarray  # N
    cutting_force: jnp.ndarray  # N
    tip_stiffness: jnp.ndarray  # N/m
    fc: jnp.ndarray  # Coulomb level, N/m of needle
    fs: jnp.ndarray  # stiction level, N/m
    vs: jnp.ndarray  # Stribeck velocity, m/s
    sigma0: jnp.ndarray  # bristle stiffness, N/m²
    sigma1: jnp.ndarray  # bristle damping, N·s/m²
    sigma2: jnp.ndarray  # viscous friction, N·s/m²
    presliding: jnp.ndarray  # presliding travel Fs/σ0 that σ0 follows, m (0: σ0 as given)
    lead_error: jnp.ndarray  # fractional lead-screw pitch error of the feed, 1
    tip_stiffening: jnp.ndarray  # b of the exponential or quadratic tip law, 1/m (0: linear)
    tip_quadratic: jnp.ndarray  # 1: the quadratic tip law, 0: the exponential (linear at b = 0)
    layer_depth: jnp.ndarray  # (L,) depth of each internal layer below the surface, m
    layer_force: jnp.ndarray  # (L,) rupture force of each internal layer, N
    layer_stiffness: jnp.ndarray  # (L,) each internal layer's own k_tip, N/m (0: tip_stiffness)
    layer_stiffening: jnp.ndarray  # (L,) each internal layer's own b, 1/m (0: tip_stiffening)
    layer_rupture: jnp.ndarray  # (L,) depth at which each layer ruptures, m (0: from its stiffness)
    contact_shift: jnp.ndarray  # prescribed runs: scene feed position minus recorded x, m
    force_bias: jnp.ndarray  # force-sensor tare added to the simulated reading, N


def make_params(tissue, fric, lead_error=0.0, dtype=jnp.float32, contact_shift_mm=0.0, force_bias_N=0.0) -> Params:
    """Params from a :class:`~axial_jax.model.tissue.Tissue`, a :class:`~axial_jax.model.friction.Friction` and the
    recording's offsets (``contact_shift_mm``: scene feed position minus recorded x; ``force_bias_N``: tare).

    A layer without a stiffness or stiffening of its own gets 0 there: it follows the tip's, also where
    an identification frees the tip's."""
    fc, fs, vs, s0, s1, s2 = fric.si()
    presliding = 0.0 if fric.presliding_mm is None else units.mm_to_m(fric.presliding_mm)
    own = lambda v: 0.0 if v is None else units.per_mm_to_per_m_divided(v)
    curved = tissue.tip_law != "linear"
    values = (
        units.per_mm_to_per_m_divided(tissue.k_N_per_mm),
        units.per_mm_to_per_m_divided(tissue.c_Ns_per_mm),
        tissue.puncture_force_N,
        tissue.cutting_force_N,
        units.per_mm_to_per_m_divided(tissue.tip_stiffness_N_per_mm),
        fc,
        fs,
        vs,
        s0,
        s1,
        s2,
        presliding,
        lead_error,
        units.per_mm_to_per_m_divided(tissue.stiffening_per_mm),
        float(tissue.tip_law == "quadratic"),
        [units.mm_to_m(layer.depth_mm) for layer in tissue.layers],
        [layer.force_N for layer in tissue.layers],
        [own(layer.stiffness_N_per_mm) for layer in tissue.layers],
        [own(layer.stiffening_per_mm if curved else None) for layer in tissue.layers],
        [0.0 if layer.rupture_mm is None else units.mm_to_m(layer.rupture_mm) for layer in tissue.layers],
        units.mm_to_m(contact_shift_mm),
        force_bias_N,
    )
    return jax.device_put(Params(*(np.asarray(v, dtype) for v in values)))  # a transfer: jnp.asarray compiles


def broadcast(params: Params, n: int, xp=jnp) -> Params:
    """Every leaf with a leading batch axis of n: (n,), or (n, L) for the layer fields."""
    def one(name, v):
        v = xp.asarray(v)
        return xp.broadcast_to(v, (n, v.shape[-1]) if name in LAYER_FIELDS else (n,))
    return Params(*(one(name, v) for name, v in zip(Params._fields, params)))


def batch_size(params: Params) -> int:
    """The batch size of a params pytree (1 if no leaf has a batch axis)."""
    own = lambda name: 1 if name in LAYER_FIELDS else 0  # a leaf's own dimensions, before any batch axis
    return max(int(np.shape(v)[0]) if np.ndim(v) > own(name) else 1 for name, v in zip(Params._fields, params))


class State(NamedTuple):
    """Interaction state carried through the rollout."""

    ruptured: jnp.ndarray  # () bool: the surface has been punctured
    compression: jnp.ndarray  # () tip compression u of the tissue ahead of the tip, along the law below, m
    bristle: jnp.ndarray  # (2,) LuGre bristle deflection (axial, tangential), m
    depth: jnp.ndarray  # () tip depth below the moving surface at the last step, m
    layer: jnp.ndarray  # () int32 number of internal layers ruptured so far
    law_stiffness: jnp.ndarray  # () k_tip of the tip law the compression is measured along, N/m (0: none yet)
    law_stiffening: jnp.ndarray  # () b of that law, 1/m


def init(dtype=jnp.float32) -> State:
    """Needle outside the tissue, nothing ruptured."""
    zero = jnp.zeros((), dtype)
    return State(jnp.zeros((), bool), zero, jnp.zeros((2,), dtype), zero, jnp.zeros((), jnp.int32), zero, zero)


def tip_force(u, k_tip, b, xp=jnp, quadratic=0.0):
    """Tip force ``k_tip·u·φ(b·u)``: φ(x) = (eˣ − 1)/x (linear at b = 0, exponential above), or
    φ(x) = 1 + x/2 where ``quadratic``."""
    x = b * u
    return k_tip * u * xp.where(quadratic > 0, 1 + x / 2, _expm1_over(x, xp))


def _expm1_over(x, xp):
    """(eˣ − 1)/x, its series near 0 (finite, with finite derivatives, at x = 0)."""
    small = xp.abs(x) < 1e-4
    safe = xp.where(small, 1.0, x)
    return xp.where(small, 1 + x / 2 + x * x / 6, xp.expm1(safe) / safe)


def tip_compression(force, k_tip, b, xp=jnp, quadratic=0.0):
    """The compression at which the tip force reaches ``force``: the inverse of :func:`tip_force`."""
    y = b * force / k_tip
    small = y < 1e-4
    safe = xp.where(small, 1.0, y)
    psi = xp.where(small, 1 - y / 2 + y * y / 3, xp.log1p(safe) / safe)
    root = 2 / (1 + xp.sqrt(1 + 2 * xp.maximum(y, 0.0)))  # the quadratic's positive root, without cancellation
    return force / k_tip * xp.where(quadratic > 0, root, psi)


LAYER_STIFFNESS_MIN = 1.0
"""The least stiffness a layer given by its rupture depth gets, N/m: where no curve of its stiffening from the
cutting level reaches its force within the span (an exponential's e^(b·u) outgrows it), the layer ruptures as
soon as its softest curve lets it."""


def layer_stiffness(span, force, cutting, b, xp=jnp, quadratic=0.0):
    """The k_tip whose tip law (stiffening ``b``) climbs from ``cutting`` to ``force`` over a compression
    ``span`` (m): ``u(force) − u(cutting) = span``, in closed form, so it is differentiable.

    Exponential: ``k = (ΔF − F_cut·b·R·φ) / (R·φ)`` with φ = (e^(b·R) − 1)/(b·R); quadratic: the positive root
    of ``k²(1 − (b·R/2)²) + k·b·(F + F_cut) − (ΔF/R)² = 0``; both ``ΔF/R`` at b = 0.
    """
    span = xp.maximum(span, 1e-6)
    x = b * span
    phi = _expm1_over(x, xp)
    rise = force - cutting
    exponential = (rise - cutting * x * phi) / (span * phi)
    slope, both = rise / span, b * (force + cutting)
    curved = 2 * slope * slope / (both + xp.sqrt(xp.maximum(both * both + (4 - x * x) * slope * slope, 0.0)) + 1e-30)
    return xp.maximum(xp.where(quadratic > 0, curved, exponential), LAYER_STIFFNESS_MIN)


NO_LAYER_FORCE = 1e6
"""The rupture force that stands for "no layer left": beyond any needle insertion, finite (so its tangents
stay finite), and small enough that its square, which the compiler may form inside the tip law's series,
stays finite in float32."""


def _next_layer(p: Params, layer, xp):
    """(depth, force, stiffness, stiffening) of the next unruptured layer, its law's 0s resolved to the tip's
    and a rupture depth's stiffness derived (:func:`layer_stiffness`); (inf, NO_LAYER_FORCE, the tip's law)
    when none is left."""
    count = p.layer_depth.shape[-1]
    if count == 0:
        return xp.inf, NO_LAYER_FORCE, p.tip_stiffness, p.tip_stiffening
    hit = xp.arange(count) == xp.asarray(layer)[..., None]
    none = layer >= count
    pick = lambda v: xp.sum(xp.where(hit, v, 0.0), axis=-1)
    depth = pick(p.layer_depth) + xp.where(none, xp.inf, 0.0)
    force = pick(p.layer_force) + xp.where(none, NO_LAYER_FORCE, 0.0)
    stiffness, stiffening, rupture = pick(p.layer_stiffness), pick(p.layer_stiffening), pick(p.layer_rupture)
    stiffening = xp.where(stiffening > 0, stiffening, p.tip_stiffening)
    derived = layer_stiffness(rupture - depth, force, p.cutting_force, stiffening, xp, p.tip_quadratic)
    stiffness = xp.where(rupture > 0, derived, xp.where(stiffness > 0, stiffness, p.tip_stiffness))
    return depth, force, stiffness, stiffening


def _moved(s: State, depth, boundary, k_tip, b, quadratic, xp):
    """The carried compression moved to ``depth``, measured along the tip law (k_tip, b) of this step.

    On the law it was carried along (or none yet, at the start) it moves by the change in depth. Where
    the law changes (the tip crossed a layer's depth ``boundary``, or a layer ruptured), it moves along
    the old law up to the boundary, carries over at the same tip force, and moves the rest along the
    new law: continuous in the boundary.
    """
    same = ((s.law_stiffness == k_tip) & (s.law_stiffening == b)) | (s.law_stiffness == 0)
    mid = xp.clip(boundary, xp.minimum(s.depth, depth), xp.maximum(s.depth, depth))
    before = xp.maximum(s.compression + (mid - s.depth), 0.0)
    force = tip_force(before, s.law_stiffness, s.law_stiffening, xp, quadratic)
    carried = tip_compression(force, k_tip, b, xp, quadratic) + (depth - mid)
    return xp.where(same, s.compression + (depth - s.depth), carried)


class Force(NamedTuple):
    """What the tissue does to the needle this step (SI)."""

    axial: jnp.ndarray  # axial force the tissue exerts on the needle (negative resists insertion), N
    torque: jnp.ndarray  # torque about the needle axis on the needle, N·m
    inserted: jnp.ndarray  # inserted length carrying friction, m
    damping: jnp.ndarray  # viscous coupling l·σ2 between needle and tissue, N·s/m


def tissue_force(frc: Force, tissue_velocity):
    """The explicit part of the force on the tissue when ``frc.damping`` joins its implicit damping.

    The viscous term ``l·σ2·(v_needle − v_tissue)`` is stiff for soft, lightly damped
    tissue; its ``−l·σ2·v_tissue`` part is integrated implicitly with the Kelvin damper.
    """
    return -frc.axial + frc.damping * tissue_velocity


def step(p: Params, s: State, depth, rel_velocity, omega, radius, dt, xp=jnp):
    """Advance the interaction by one step (the engines' inner loop: each argument is one of the step's
    kinematic quantities, so they stay plain positional arrays rather than a record built every step).

    Args:
      p: physical parameters.
      s: state after the previous step.
      depth: tip position minus surface position now, m (negative before contact).
      rel_velocity: needle velocity minus tissue velocity along the axis, m/s.
      omega: needle angular velocity about its axis, rad/s.
      radius: needle outer radius D/2, m.
      dt: timestep, s.
      xp: array namespace, jax.numpy (default) or numpy (the native engine's batch arrays).

    Returns:
      (new state, :class:`Force` on the needle).
    """
    layered = p.layer_depth.shape[-1] > 0
    layer_depth, layer_force, layer_stiffness, layer_stiffening = _next_layer(p, s.layer, xp)
    if layered:
        loading = s.ruptured & (depth >= layer_depth)  # the tip indents the next layer, along its law
        k_tip = xp.where(loading, layer_stiffness, p.tip_stiffness)
        b = xp.where(loading, layer_stiffening, p.tip_stiffening)
    else:  # static: the tip's law throughout, which the where above picks, as a loop invariant (the yields'
        # compressions below then hoist out of a rollout's time loop instead of being recomputed each step)
        shape = np.broadcast_shapes(xp.shape(s.ruptured), xp.shape(depth), xp.shape(p.tip_stiffness),
                                    xp.shape(p.tip_stiffening))
        k_tip, b = xp.broadcast_to(p.tip_stiffness, shape), xp.broadcast_to(p.tip_stiffening, shape)
    compression = lambda force: tip_compression(force, k_tip, b, xp, p.tip_quadratic)
    cut = compression(p.cutting_force)
    if layered:
        u_layer = xp.minimum(compression(layer_force), cut + xp.maximum(depth - layer_depth, 0.0))
        moved = _moved(s, depth, layer_depth, k_tip, b, p.tip_quadratic, xp)
    else:  # with no layer the law never changes and the yield after rupture is the cutting force's
        u_layer, moved = cut, s.compression + (depth - s.depth)
    u_yield = xp.where(s.ruptured, u_layer, compression(p.puncture_force))
    u = xp.clip(moved, 0.0, xp.minimum(u_yield, xp.maximum(depth, 0.0)))
    f_tip = tip_force(u, k_tip, b, xp, p.tip_quadratic)
    ruptured = s.ruptured | (f_tip >= p.puncture_force * (1 - 1e-6))
    broke = s.ruptured & (depth >= layer_depth) & (f_tip >= layer_force * (1 - 1e-6))
    layer = s.layer + broke.astype(s.layer.dtype)

    inserted = xp.where(ruptured, xp.maximum(depth, 0.0), 0.0)
    vel = xp.stack([rel_velocity, omega * radius], axis=-1)
    sigma0 = friction.bristle_stiffness(p.sigma0, p.fs, p.presliding, xp)
    z, zdot = friction.bristle_step(s.bristle, vel, dt, p.fc, p.fs, p.vs, sigma0, xp)
    z = xp.where((inserted > 0)[..., None], z, 0.0)
    col = lambda v: xp.asarray(v)[..., None]  # a per-rollout value against the (axial, tangential) axis
    f = friction.force_per_length(z, zdot, vel, col(sigma0), col(p.sigma1), col(p.sigma2)) * col(inserted)
    state = State(ruptured, u, z, depth, layer, k_tip, b)
    return state, Force(-(f_tip + f[..., 0]), -f[..., 1] * radius, inserted, inserted * p.sigma2)
