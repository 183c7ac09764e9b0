"""Result directories: JSON with the full configuration and versions, arrays, figures.

Everything is staged and moved into place only when complete (:mod:`axial_jax.output.atomic`),
so a failed run leaves no half-written result behind. A study's result says what it holds
(``to_dict``); its figures are :mod:`axial_jax.output.plots`'; :func:`write` puts them on disk.
"""

import dataclasses
import datetime
import json
import math
import platform
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

from axial_jax.output import atomic, plots

PACKAGES = ("axial_jax", "jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "optax")


def versions() -> dict:
    """Versions of Python and of the packages that produce a result, and the source's git commit."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    out["commit"] = commit()
    return out


def commit(root: Path = Path(__file__).resolve().parents[2]):
    """The git commit checked out in ``root`` (the source tree axial_jax runs from), read from ``.git``
    itself; None outside a checkout. Uncommitted changes are not seen."""
    git = root / ".git"
    try:
        if git.is_file():  # a worktree: "gitdir: PATH"
            git = (root / git.read_text().split(":", 1)[1].strip()).resolve()
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref: "):
            return head or None
        ref = head[5:]
        common = (git / (git / "commondir").read_text().strip()).resolve() if (git / "commondir").is_file() else git
        for base in (git, common):
            if (base / ref).is_file():
                return (base / ref).read_text().strip()
        for line in (common / "packed-refs").read_text().splitlines():
            if line.endswith(f" {ref}"):
                return line.split()[0]
    except (OSError, IndexError, UnicodeDecodeError):
        pass
    return None


def jsonable(obj):
    """Dataclasses, tuples, numpy scalars and arrays as plain JSON values (NaN/inf as null)."""
    if hasattr(obj, "to_dict") and not isinstance(obj, type):
        return jsonable(obj.to_dict())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def write(out_dir, result: dict, arrays: dict = None, figures: dict = None, texts: dict = None):
    """Write ``result.json`` (+ ``history.npz``-style arrays and PNG figures) as one whole result.

    An earlier result in ``out_dir`` is replaced in one step (:func:`axial_jax.output.atomic.directory`), and a
    line on stderr says so and when it was written;
    a directory holding other files is refused.

    Args:
      out_dir: the result directory.
      result: the JSON object; ``created`` (the UTC date and time) and ``versions`` are added if missing.
      arrays: {file name: {array name: array}} saved with ``np.savez``.
      figures: {file name: matplotlib figure} saved as PNG, then closed (also on failure).
      texts: {file name: text} saved as UTF-8 (e.g. CSV tables).
    """
    import jax

    from axial_jax.output import checks as outputs

    try:
        if jax.process_index() != 0:  # multi-host: one writer
            return
        outputs.replaceable(out_dir, "result directory")
        replaced = earlier(out_dir)
        result = dict(result)
        result.setdefault("created", datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"))
        result.setdefault("versions", versions())
        with atomic.directory(out_dir) as stage:
            for name, content in (arrays or {}).items():
                np.savez(stage / name, **content)
            for name, fig in (figures or {}).items():
                fig.savefig(stage / name, dpi=120, bbox_inches="tight")
            for name, text in (texts or {}).items():
                (stage / name).write_text(text, encoding="utf-8")
            (stage / "result.json").write_text(json.dumps(jsonable(result), indent=2) + "\n")
        if replaced:
            print(f"axial-jax: replacing {out_dir} (written {replaced})", file=sys.stderr)
    finally:
        plots.close(figures or {})


def earlier(out_dir):
    """When the result in ``out_dir`` was written (its ``created``, else its file's time), or None if none is."""
    path = Path(out_dir) / "result.json"
    if not path.is_file():
        return None
    try:
        created = json.loads(path.read_text()).get("created")
    except (OSError, ValueError, AttributeError):
        created = None
    if isinstance(created, str):
        return created
    stamp = datetime.datetime.fromtimestamp(path.stat().st_mtime, datetime.timezone.utc)
    return stamp.strftime("%Y-%m-%d %H:%M:%S UTC")


def save_identification(result, out_dir, context: dict = None, truth: dict = None):
    """An identification's result directory (:class:`~axial_jax.identification.result.Result`): result.json (with
    ``context``: configuration, source, device), history.npz, fit.csv and the figures, as one whole result."""
    data = {**result.to_dict(truth), **(context or {})}
    history = {"best_fitness": result.history_fitness,
               **{f"best_{n}": result.history[:, :, i] for i, n in enumerate(result.names)}}
    config = (context or {}).get("config")
    kind = getattr(getattr(config, "objective", None), "kind", None)  # an IdentifyConfig's
    one_fit = result.fits and result.references and int(result.row.max()) == 0
    texts = {"fit.csv": result.fit_csv(0)} if one_fit else {}
    write(out_dir, data, {"history.npz": history}, plots.identification(result, truth, kind), texts)
