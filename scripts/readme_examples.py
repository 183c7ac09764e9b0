"""Run every command of the README's ``bash`` blocks as written, in order, and check what the README
says of them: each identification's 95 % intervals hold its twin's truth (see :func:`allowed_sigma`),
no warning names a remedy already taken or calls a parameter ill-determined that the result calls
identifiable, and the studies' headline numbers are the README's. Prints each command's summary line
and wall time.

    python scripts/readme_examples.py            # from the repository root; writes results/ and /tmp
    python scripts/readme_examples.py --match ref.csv   # only the commands that make or read /tmp/ref.csv

Skipped: installs, the test suite, a GPU-sized job on a CPU, and a command whose input the README
leaves to the user (``measured.csv``) or does not bundle (``depth_force.csv``); Chromium's screenshot where Chromium is absent.
"""

import argparse
import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

TRUTHS = {  # the twin truth of each README identification, by its --out
    "results/identify": {"k_N_per_mm": 2.165, "c_Ns_per_mm": 0.754},
    "results/ref": {"k_N_per_mm": 2.0, "c_Ns_per_mm": 0.9},
    "results/nuisance": {"k_N_per_mm": 2.0, "c_Ns_per_mm": 0.9, "friction_scale": 1.0, "contact_mm": 20.0,
                         "force_bias_N": 0.0, "cutting_force_N": 0.25},
    "results/rig": {"contact_mm": 9.0, "force_bias_N": 0.02, "cutting_force_N": 0.25, "friction_scale": 1.0},
    "results/polished": {"k_N_per_mm": 2.165, "c_Ns_per_mm": 0.754},
}

CLAIMS = {  # what the README says a study's result holds: (key path, expected, tolerance)
    "results/compensate": [(("positioning", "direct_coincidence"), 0.40, 0.0),
                           (("positioning", "compensated_coincidence"), 1.0, 0.0)],
    "results/velocity": [(("optimal_velocity_mm_s",), 12.55, 0.01)],
}


def allowed_sigma(m: int, level: float = 0.95) -> float:
    """How far, in standard deviations, a truth may lie beyond its 95 % interval's end when ``m`` intervals
    are checked at once: the Šidák margin ``z_m − z_95``, ``z_m`` the normal quantile of simultaneous
    intervals of joint level ``level`` (2.95 for 16: 0.99 σ beyond the end).

    A calibrated 95 % interval misses its truth one time in twenty: with every interval right, some of
    the nuisance example's six miss on 24.5 % of noise seeds (400 seeds; each parameter on 4–6.3 %), some
    of the README's 16 on about half (1 − 0.95¹⁶ = 56 % were they independent), so 'every interval holds'
    fails on honest intervals (the nuisance example's friction_scale: its least-squares minimum lies
    2.83 σ from the truth on /tmp/ref.csv's noise, 0.87 σ beyond its interval's end). 'Every truth within
    its simultaneous interval' fails on them at most 5 % of the time (Šidák's inequality holds for any
    correlation). One noise draw cannot tell a bias of 2–3 σ from chance (the contact held at a detected
    19.975 mm instead of the twin's 20 put c 2.8 σ off, 0.56 σ beyond its end): biases are the tests'
    to catch (tests/test_nuisance.py: twin minima against their truths, a held contact the detection
    leaves alone); this catches a miss beyond chance."""
    from scipy import special

    return float(special.ndtri(1 - (1 - level ** (1 / m)) / 2) - special.ndtri(0.5 + level / 2))


MARGIN = allowed_sigma(sum(len(t) for t in TRUTHS.values()))


def commands(readme: str) -> list:
    """The README's bash commands, one per entry: continuation lines joined, a here-document kept whole."""
    out = []
    for block in re.findall(r"```bash\n(.*?)```", readme, re.S):
        lines, current = block.splitlines(), ""
        i = 0
        while i < len(lines):
            line = lines[i]
            heredoc = re.search(r"<<'(\w+)'$", line)
            if heredoc:
                end = lines.index(heredoc.group(1), i + 1)
                out.append("\n".join(lines[i:end + 1]))
                i = end + 1
                continue
            current += line.rstrip("\\").rstrip() + " " if line.endswith("\\") else line
            if not line.endswith("\\"):
                out.append(current.strip())
                current = ""
            i += 1
    return [c for c in out if c]


def skip(command: str, gpu: bool):
    if command.startswith("pip ") or "pytest" in command:
        return "install or test suite"
    if "# on a GPU" in command and not gpu:
        return "sized for a GPU"
    if "measured.csv" in command or "depth_force.csv" in command:
        return "the user's own data, or a file the README does not bundle"
    if "screenshot_report" in command and not (shutil.which("chromium")):
        return "no Chromium"
    return None


def _at(tree, path):
    for key in path:
        tree = tree[key]
    return tree


def check(out_dir: str, stderr: str, notes: list = None) -> list:
    """What is wrong with the result in ``out_dir`` against the README's claims; a truth beyond its 95 %
    interval but within :data:`MARGIN` standard deviations of it goes to ``notes``."""
    path = ROOT / out_dir / "result.json"
    if not path.is_file():
        return []
    result, problems = json.loads(path.read_text()), []
    table = result.get("parameters", {})
    for name, truth in TRUTHS.get(out_dir, {}).items():
        (lo, hi), std = table[name]["ci95"], table[name].get("std") or 0.0
        if not lo <= truth <= hi:
            beyond = (lo - truth if truth < lo else truth - hi) / std if std > 0 else float("inf")
            line = (f"{name}'s interval [{lo:.6g}, {hi:.6g}] misses the truth {truth:g} by {beyond:.2f} σ "
                    f"(σ = {std:.3g}; {MARGIN:.2f} σ allowed for {sum(len(t) for t in TRUTHS.values())} "
                    "intervals at 95 % jointly)")
            (problems if beyond > MARGIN else notes if notes is not None else []).append(line)
    free = {n for n, e in table.items() if e.get("free")}
    for remedy in re.findall(r"free more parameters \(([^)]*)\)", stderr):
        if free & {n.strip() for n in remedy.split(",")}:
            problems.append(f"a misfit warning names parameters already free: {remedy}")
    for weak in re.findall(r"condition number [^:]*: the data barely fix the combination of ([\w, ]+);", stderr):
        for name in (n.strip() for n in weak.split(",")):
            if table.get(name, {}).get("identifiable"):
                problems.append(f"{name} is called ill-conditioned and identifiable at once")
    for key, expected, tolerance in CLAIMS.get(out_dir, []):
        value = _at(result, key)
        if abs(value - expected) > tolerance:
            problems.append(f"{'.'.join(key)} = {value:.4g}, the README says {expected:g}")
    return problems


def main() -> int:
    import jax

    gpu = jax.default_backend() != "cpu"
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--match", metavar="REGEX", default=None,
                        help="run only the commands this regular expression finds (with the ones they need)")
    args = parser.parse_args()
    failed = 0
    for command in commands((ROOT / "README.md").read_text()):
        first = command.splitlines()[0]
        if args.match and not re.search(args.match, command):
            continue
        why = skip(command, gpu)
        if why:
            print(f"skip ({why}): {first}")
            continue
        start = time.perf_counter()
        run = subprocess.run(["bash", "-c", command], cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - start
        out_dir = re.search(r"--out (\S+)", command)
        problems = [] if run.returncode == 0 else [f"exit {run.returncode}: {run.stderr.strip()[-400:]}"]
        notes = []
        if out_dir and run.returncode == 0:
            problems += check(out_dir.group(1), run.stderr, notes)
        failed += bool(problems)
        summary = run.stdout.strip().splitlines()[-1] if run.stdout.strip() else ""
        print(f"{'FAIL' if problems else 'ok'} ({wall:.1f} s): {first}\n    {summary}")
        for line in run.stderr.splitlines():
            if line.startswith("axial-jax: warning:"):
                print(f"    {line}")
        for note in notes:
            print(f"    note: {note}")
        for p in problems:
            print(f"    !! {p}")
    print(f"{failed} command(s) failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
