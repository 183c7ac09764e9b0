"""The (k, c) fitness landscape: one batch, grid shape, minimum at the truth; the CLI."""

import json

import numpy as np
import pytest
from conftest import SHORT

from axial_jax.cli import main as cli
from axial_jax.engines import twin
from axial_jax.errors import InputError
from axial_jax.identification import landscape
from axial_jax.identification.config import Bounds
from axial_jax.model import interaction
from axial_jax.model.fitness import Objective
from axial_jax.output import plots

# a box whose grid centre is the paper's truth (k = 2.165 N/mm, c = 0.754 N·s/mm)
BOX = Bounds(k_N_per_mm=(1.865, 2.465), c_Ns_per_mm=(0.554, 0.954))
N_K, N_C = 5, 3


@pytest.fixture(scope="module")
def land(scene, scene_config, engine):
    reference = twin.simulate(scene, scene_config, SHORT, engine=engine)
    xs = engine.inputs(reference.signals(scene.dt))
    base = interaction.make_params(scene_config.tissue, scene_config.friction)
    return landscape.grid(engine, xs, base, Objective(), BOX, N_K, N_C)


def test_grid_shape_axes_and_minimum_at_the_truth(land):
    assert land.fitness.shape == (N_C, N_K)
    np.testing.assert_allclose(land.k_N_per_mm, np.linspace(1.865, 2.465, N_K))
    np.testing.assert_allclose(land.c_Ns_per_mm, np.linspace(0.554, 0.954, N_C))
    assert np.all(np.isfinite(land.fitness))
    k, c, j = land.minimum
    assert (k, c) == pytest.approx((2.165, 0.754))
    assert j < 1e-3 * np.median(land.fitness)
    # fitness grows away from the truth along both axes
    assert np.all(np.diff(land.fitness[1, 2:]) > 0) and np.all(np.diff(land.fitness[1, :3]) < 0)
    assert land.fitness[0, 2] > j and land.fitness[2, 2] > j


def test_figure_draws(land):
    fig = plots.landscape(land, truth={"k_N_per_mm": 2.165, "c_Ns_per_mm": 0.754}, estimate=(2.2, 0.75))
    assert fig.axes[0].get_xlabel() == "k (N/mm)"


def test_grid_needs_two_points(engine):
    with pytest.raises(InputError, match="n_k"):
        landscape.grid(engine, None, None, Objective(), BOX, 1, 3)


def test_cli_writes_the_landscape(tmp_path):
    cfg = tmp_path / "box.toml"
    cfg.write_text('[bounds]\nk_N_per_mm = [1.865, 2.465]\nc_Ns_per_mm = [0.554, 0.954]\n'
                   '[protocol]\ndepth_mm = 10.0\ndwell_s = 0.5\n')
    out = tmp_path / "land"
    assert cli.main(["landscape", "--config", str(cfg), "--grid-k", "5", "--grid-c", "3", "--quiet",
                     "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["min_k_N_per_mm"] == pytest.approx(2.165)
    assert result["min_c_Ns_per_mm"] == pytest.approx(0.754)
    assert result["rollouts"] == 15
    assert np.load(out / "landscape.npz")["fitness"].shape == (3, 5)
    assert (out / "landscape.png").is_file()


def test_cli_bad_grid_is_one_line_exit_2(tmp_path, capsys):
    out = tmp_path / "none"
    assert cli.main(["landscape", "--grid-k", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("axial-jax: error:") and "\n" not in err
    assert not out.exists()
