"""Realistic needle-insertion recordings from a model that is deliberately not axial_jax's, with their truth.

The force follows Okamura, Simone & O'Leary's decomposition (IEEE TBME 51(10), 2004) on a
fixed tissue, with no Kelvin element and no tip-compression state:

* the needle starts ``contact_mm`` of recorded travel off the tissue (force: the sensor's tare);
* before the capsule ruptures, a quadratic stiffness force ``a1·d + a2·d²`` in the indentation d;
  at the capsule's rupture force it drops to the cutting level;
* after it: a constant cutting force plus Coulomb and viscous friction along the inserted
  length (Karnopp's model at a forward speed);
* internal layers, each met at its own depth, load with their own stiffness (linear plus
  quadratic in the indentation of that layer) until their own rupture force above the
  cutting level, then drop back to it;
* the recording: tare, band-limited (coloured) plus white noise, irregular 200–1000 Hz
  sampling, an optional digitised curve (points every ``digitise_mm`` joined linearly) and
  quantisation.

:func:`draw` makes a random insertion (seeded), :func:`record` its recording and truth
(contact, each rupture's depth below the surface, x, peak force and drop, the true total
noise std: of the recorded force minus the noise-free one, digitised alike). As a script it
writes CSVs ``t_s, x_mm, force_N`` and their truth:

    python benchmarks/generator.py --seeds 0,1,2 --layers 3 --out results/generated
"""

import json
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from arguments import Parser, run_script, seed_list

from axial_jax.data.reference import Reference
from axial_jax.errors import InputError

NOISE_GRID_HZ = 5000.0
"""The fine clock on which the coloured noise is drawn before it is sampled."""


@dataclass(frozen=True)
class Layer:
    """An internal structure: met at ``onset_mm`` below the surface, loading with its own stiffness
    until the tip force stands ``force_N`` above the cutting level, then rupturing."""

    onset_mm: float
    force_N: float
    stiffness_N_per_mm: float
    stiffening_N_per_mm2: float = 0.0

    def rupture_mm(self) -> float:
        """Depth below the surface at which it ruptures."""
        return self.onset_mm + _reach(self.stiffness_N_per_mm, self.stiffening_N_per_mm2, self.force_N)


@dataclass(frozen=True)
class Insertion:
    """One insertion at constant speed after a short acceleration (mm·s·N)."""

    velocity_mm_s: float = 5.0
    length_mm: float = 50.0
    contact_mm: float = 8.0
    tare_N: float = 0.05
    capsule_linear_N_per_mm: float = 0.02
    capsule_quadratic_N_per_mm2: float = 0.012
    capsule_force_N: float = 1.4
    cutting_force_N: float = 0.3
    coulomb_N_per_mm: float = 0.02
    viscous_Ns_per_mm2: float = 0.001
    layers: tuple = ()
    coloured_noise_N: float = 0.015
    band_hz: float = 30.0
    white_noise_N: float = 0.005
    rate_hz: tuple = (200.0, 1000.0)
    digitise_mm: float = None
    quantum_N: float = 0.002
    accelerate_s: float = 0.2

    def capsule_mm(self) -> float:
        """Indentation at which the capsule ruptures."""
        return _reach(self.capsule_linear_N_per_mm, self.capsule_quadratic_N_per_mm2, self.capsule_force_N)


def _reach(linear, quadratic, force):
    """The indentation d at which ``linear·d + quadratic·d²`` reaches ``force``."""
    if quadratic <= 0:
        return force / linear
    return (-linear + np.sqrt(linear**2 + 4 * quadratic * force)) / (2 * quadratic)


def draw(seed: int, layers: int = 3, **fixed) -> Insertion:
    """A random plausible insertion with ``layers`` internal layers (0 to 3); ``fixed`` overrides fields."""
    if not 0 <= layers <= 3:
        raise InputError(f"layers must be 0 to 3, got {layers}")
    rng = np.random.default_rng(seed)
    ins = Insertion(velocity_mm_s=rng.uniform(2.0, 8.0), contact_mm=rng.uniform(4.0, 12.0),
                    tare_N=rng.uniform(-0.2, 0.2), capsule_linear_N_per_mm=rng.uniform(0.0, 0.05),
                    capsule_quadratic_N_per_mm2=rng.uniform(0.006, 0.02), capsule_force_N=rng.uniform(1.0, 2.0),
                    cutting_force_N=rng.uniform(0.1, 0.4), coulomb_N_per_mm=rng.uniform(0.01, 0.04),
                    coloured_noise_N=rng.uniform(0.008, 0.025), band_hz=rng.uniform(10.0, 60.0),
                    white_noise_N=rng.uniform(0.002, 0.008))
    depth, out = ins.capsule_mm() + rng.uniform(2.0, 4.0), []
    for _ in range(layers):
        layer = Layer(onset_mm=depth, force_N=rng.uniform(0.5, 1.2), stiffness_N_per_mm=rng.uniform(0.3, 1.5),
                      stiffening_N_per_mm2=rng.uniform(0.0, 0.2))
        out.append(layer)
        depth = layer.rupture_mm() + rng.uniform(2.0, 5.0)
    length = max(ins.length_mm, ins.contact_mm + depth + 2.0)
    return replace(ins, layers=tuple(out), length_mm=length, **fixed)


def motion(ins: Insertion, rng) -> tuple:
    """Irregular sample times and the needle's recorded x at them (a smooth start, then constant speed)."""
    low, high = ins.rate_hz
    a = ins.accelerate_s
    duration = a / 2 + ins.length_mm / ins.velocity_mm_s
    steps = rng.uniform(1.0 / high, 1.0 / low, int(duration * high) + 2)
    t = np.concatenate([[0.0], np.cumsum(steps)])
    t = t[t <= duration]
    x = ins.velocity_mm_s * np.where(t < a, t**2 / (2 * a), t - a / 2)
    return t, x, ins.velocity_mm_s * np.minimum(t / a, 1.0)


def clean_force(ins: Insertion, x, v) -> np.ndarray:
    """The noise-free force (tare included) along a forward insertion."""
    d = np.maximum(x - ins.contact_mm, 0.0)
    capsule = ins.capsule_mm()
    force = ins.capsule_linear_N_per_mm * d + ins.capsule_quadratic_N_per_mm2 * d**2
    after = d >= capsule
    inserted = np.where(after, d, 0.0)
    friction = inserted * (ins.coulomb_N_per_mm * np.sign(v) + ins.viscous_Ns_per_mm2 * v)
    tip = np.full_like(d, ins.cutting_force_N)
    for layer in ins.layers:
        s = np.clip(d - layer.onset_mm, 0.0, None)
        loading = (d >= layer.onset_mm) & (d < layer.rupture_mm())
        tip += np.where(loading, layer.stiffness_N_per_mm * s + layer.stiffening_N_per_mm2 * s**2, 0.0)
    return ins.tare_N + np.where(after, tip + friction, force)


def coloured(ins: Insertion, t, rng) -> np.ndarray:
    """Band-limited Gaussian noise of std ``coloured_noise_N`` (white noise low-passed at ``band_hz``), at t."""
    grid = np.arange(0.0, t[-1] + 2.0 / NOISE_GRID_HZ, 1.0 / NOISE_GRID_HZ)
    spectrum = np.fft.rfft(rng.normal(size=grid.size))
    spectrum[np.fft.rfftfreq(grid.size, 1.0 / NOISE_GRID_HZ) > ins.band_hz] = 0.0
    noise = np.fft.irfft(spectrum, grid.size)
    return np.interp(t, grid, noise * ins.coloured_noise_N / noise.std())


def record(ins: Insertion, seed: int = 0) -> tuple:
    """(the recording as a :class:`Reference`, its truth as a dict) of an insertion."""
    rng = np.random.default_rng(seed)
    t, x, v = motion(ins, rng)
    clean = clean_force(ins, x, v)
    force = clean + coloured(ins, t, rng) + rng.normal(0.0, ins.white_noise_N, t.size)
    if ins.digitise_mm:
        points = np.arange(x[0], x[-1] + ins.digitise_mm, ins.digitise_mm)
        digitise = lambda values: np.interp(x, points, np.interp(points, x, values))
        force, clean = digitise(force), digitise(clean)
    if ins.quantum_N:
        force = np.round(force / ins.quantum_N) * ins.quantum_N
    return Reference(t, x, force), truth(ins, clean, force)


def stopped(ref: Reference, at_fraction: float = 0.6, stop_s: float = 2.0, rate_hz: float = 500.0) -> tuple:
    """(the recording with the needle stopped ``stop_s`` where it has come ``at_fraction`` of its way, the force
    relaxing by a third meanwhile (a tissue's stress relaxation, time constant 0.3 s) and going on as before after
    it, the first stopped sample's index, how many samples the stop adds)."""
    i = int(np.searchsorted(ref.x_mm, ref.x_mm[0] + at_fraction * (ref.x_mm[-1] - ref.x_mm[0])))
    t_stop = np.arange(1, int(stop_s * rate_hz) + 1) / rate_hz
    f_stop = ref.force_N[i - 1] * (2 / 3 + np.exp(-t_stop / 0.3) / 3)
    return Reference(np.r_[ref.t_s[:i], ref.t_s[i - 1] + t_stop, ref.t_s[i:] + stop_s],
                     np.r_[ref.x_mm[:i], np.full(t_stop.size, ref.x_mm[i - 1]), ref.x_mm[i:]],
                     np.r_[ref.force_N[:i], f_stop, ref.force_N[i:]]), i, t_stop.size


def spiked(ref: Reference, seed: int = 1) -> Reference:
    """The recording with a force sensor's three spikes of 1-3 samples each, 2-3 N up or down, at a fifth, half and
    three quarters of its samples."""
    rng, force = np.random.default_rng(seed), ref.force_N.copy()
    for fraction, length, height in ((0.2, 3, 3.0), (0.5, 2, -2.0), (0.75, 1, 2.5)):
        start = int(fraction * force.size)
        force[start:start + length] += height * rng.uniform(0.8, 1.2, length)
    return Reference(ref.t_s, ref.x_mm, force)


def truth(ins: Insertion, clean, force) -> dict:
    """Contact, every rupture (the capsule first) and the true total noise of a recording."""
    friction = lambda depth: depth * (ins.coulomb_N_per_mm + ins.viscous_Ns_per_mm2 * ins.velocity_mm_s)
    capsule = ins.capsule_mm()
    events = [(capsule, ins.capsule_force_N, ins.capsule_force_N - ins.cutting_force_N - friction(capsule))]
    events += [(layer.rupture_mm(), ins.cutting_force_N + layer.force_N + friction(layer.rupture_mm()), layer.force_N)
               for layer in ins.layers]
    events = [{"depth_mm": float(depth), "x_mm": float(ins.contact_mm + depth), "force_N": float(ins.tare_N + peak),
               "drop_N": float(drop)} for depth, peak, drop in events]
    return {"contact_mm": ins.contact_mm, "tare_N": ins.tare_N, "capsule": events[0], "layers": events[1:],
            "noise_std_N": float(np.std(force - clean)), "insertion": asdict(ins)}


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=seed_list, default="0", help="seeds, one recording each: 0,2,5-7 (default 0)")
    p.add_argument("--layers", type=int, default=3, help="internal layers of each insertion, 0 to 3 (default 3)")
    p.add_argument("--digitise-mm", type=float, default=None,
                   help="join points this far apart, mm, as a digitised curve would (default: off)")
    p.add_argument("--quantum-N", type=float, default=Insertion.quantum_N,
                   help=f"force quantisation step, N (default {Insertion.quantum_N}; 0: off)")
    p.add_argument("--out", metavar="DIR", default="results/generated", help="folder of the CSVs and truth")
    return p


def run(args):
    seeds = args.seeds
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for seed in seeds:
        ins = draw(seed, args.layers, digitise_mm=args.digitise_mm, quantum_N=args.quantum_N or None)
        ref, known = record(ins, seed)
        (out / f"insertion_{seed}.csv").write_text(ref.to_csv())
        (out / f"insertion_{seed}.json").write_text(json.dumps(known, indent=2) + "\n")
        print(f"seed {seed}: {len(ref.t_s)} samples, contact {known['contact_mm']:.3f} mm, "
              f"{len(known['layers'])} layer(s), noise {known['noise_std_N']:.4f} N -> {out}/insertion_{seed}.csv")


def main(argv=None) -> int:
    return run_script("generator", parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
