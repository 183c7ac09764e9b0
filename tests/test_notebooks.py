"""The notebooks are committed without outputs and run, sized small, on the CPU."""

import base64
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # end to end: CI runs it; the README's quick command leaves it out

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def _ids(path):
    return path.stem


def test_there_are_notebooks():
    assert [p.name for p in NOTEBOOKS][:1] == ["01_identification.ipynb"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids)
def test_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.outputs == [] and c.execution_count is None for c in code)
    parameters = [c for c in code if "parameters" in c.metadata.get("tags", [])]
    assert len(parameters) == 1 and "AXIAL_JAX_NOTEBOOK_SMALL" in parameters[0].source


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids)
def test_runs_small(path, tmp_path, monkeypatch):
    """Every cell runs without error in the small size, and the figures are displayed."""
    monkeypatch.setenv("AXIAL_JAX_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # the notebooks' scratch files land here, cleaned by pytest
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    pngs = [o["data"]["image/png"] for o in outputs if "image/png" in o.get("data", {})]
    assert pngs and all(base64.b64decode(p)[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert not [o for o in outputs if o.output_type == "error"]
    # a reader sees results and notes, never a warning or a progress bar's debris on stderr
    assert [o.text for o in outputs if o.output_type == "stream" and o.name == "stderr"] == []


@pytest.mark.parametrize("path", NOTEBOOKS, ids=_ids)
def test_the_size_follows_the_device(path, monkeypatch):
    """small for the test suite, a few minutes on a CPU by default, the paper's on a GPU."""
    import jax

    cell = next(c for c in nbformat.read(path, as_version=4).cells if "parameters" in c.metadata.get("tags", []))
    for small, backend, size in (("1", "cpu", "small"), (None, "cpu", "cpu"), (None, "gpu", "paper")):
        if small:
            monkeypatch.setenv("AXIAL_JAX_NOTEBOOK_SMALL", small)
        else:
            monkeypatch.delenv("AXIAL_JAX_NOTEBOOK_SMALL", raising=False)
        monkeypatch.setattr(jax, "default_backend", lambda: backend)
        namespace = {}
        exec(cell.source, namespace)
        assert namespace["SIZE"] == size
