"""Run every command of the README's ``bash`` blocks as written, in order, and check what the README
says of them: each identification's 95 % intervals hold its twin's truth, no warning names a remedy
already taken or calls a parameter ill-determined that the result calls identifiable, and the
studies' headline numbers are the README's. Prints each command's summary line and wall time.

    python scripts/readme_examples.py            # from the repository root; writes results/ and /tmp

Skipped: installs, the test suite, a GPU-sized job on a CPU, and a command whose input the README
leaves to the user (``measured.csv``); Chromium's screenshot where Chromium is absent.
"""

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
    if "measured.csv" in command:
        return "the user's own data"
    if "screenshot_report" in command and not (shutil.which("chromium")):
        return "no Chromium"
    return None


def _at(tree, path):
    for key in path:
        tree = tree[key]
    return tree


def check(out_dir: str, stderr: str) -> list:
    """What is wrong with the result in ``out_dir`` against the README's claims."""
    path = ROOT / out_dir / "result.json"
    if not path.is_file():
        return []
    result, problems = json.loads(path.read_text()), []
    table = result.get("parameters", {})
    for name, truth in TRUTHS.get(out_dir, {}).items():
        lo, hi = table[name]["ci95"]
        if not lo <= truth <= hi:
            problems.append(f"{name}'s interval [{lo:.6g}, {hi:.6g}] misses the truth {truth:g}")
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
    failed = 0
    for command in commands((ROOT / "README.md").read_text()):
        first = command.splitlines()[0]
        why = skip(command, gpu)
        if why:
            print(f"skip ({why}): {first}")
            continue
        start = time.perf_counter()
        run = subprocess.run(["bash", "-c", command], cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - start
        out_dir = re.search(r"--out (\S+)", command)
        problems = [] if run.returncode == 0 else [f"exit {run.returncode}: {run.stderr.strip()[-400:]}"]
        if out_dir and run.returncode == 0:
            problems += check(out_dir.group(1), run.stderr)
        failed += bool(problems)
        summary = run.stdout.strip().splitlines()[-1] if run.stdout.strip() else ""
        print(f"{'FAIL' if problems else 'ok'} ({wall:.1f} s): {first}\n    {summary}")
        for line in run.stderr.splitlines():
            if line.startswith("axial-jax: warning:"):
                print(f"    {line}")
        for p in problems:
            print(f"    !! {p}")
    print(f"{failed} command(s) failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
