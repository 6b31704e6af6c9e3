"""The paper reproduction: the acceptance figures of Table 1, the long run, and the JSON shape."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines import cli, reproduce


@pytest.fixture(scope="module")
def result():
    return reproduce.reproduce(seed=0, iterations=5, long_iterations=50)


def test_sigma_falls_at_every_iteration_on_every_axis(result):
    sigma = result["sigma"]
    assert sigma.shape == (6, 3)
    assert np.all(np.diff(sigma, axis=0) < 0), sigma


def test_five_iterations_remove_more_than_half_the_error_in_x_and_y(result):
    ratio = result["sigma"][5] / result["sigma"][0]
    assert ratio[0] <= 0.45 and ratio[1] <= 0.45, ratio  # the paper: 0.32 and 0.30


@pytest.mark.parametrize("label", ["LSI², paper settings (unconstrained)", "LSI², paper settings, constrained"])
def test_lsi2_with_the_papers_settings_does_not_diverge_over_50_iterations(result, label):
    paper = result["document"]["long_run"]["laws"][label]
    assert not paper["diverged"]
    curve = np.array(paper["sigma_by_iteration"]["x"])
    assert curve[-1] < 0.25 * curve[0]
    assert curve[-1] <= 1.1 * curve[10:].min()  # still at its best at the end: no late growth


def test_the_plain_update_first_converges_then_degrades(result):
    # The paper's claim (Sec. 2-3), measured here: record, don't assume. If this ever fails, the
    # README's long-run paragraph must change with it.
    # Converging is measured on x; degrading on the worst axis (with the advance it is θ that
    # degrades first: σ_θ 0.04° at iteration 10, 0.26° at 50, while σ_x turns up only later).
    laws = result["document"]["long_run"]["laws"]
    for label in ("plain update (eq. 3), no advance", "plain update (eq. 3), advance 40"):
        by_axis = laws[label]["sigma_by_iteration"]
        plain = np.array(by_axis["x"])
        assert plain[1:20].min() < 0.7 * plain[0], label
        growth = max(by_axis[k][-1] / min(by_axis[k][1:]) for k in ("x", "y", "theta_deg"))
        assert growth > 1.3, label
    # with the advance it learns faster than LSI² at first (iteration 10)
    lsi2 = laws["LSI², paper settings (unconstrained)"]["sigma_by_iteration"]["x"]
    assert laws["plain update (eq. 3), advance 40"]["sigma_by_iteration"]["x"][10] < lsi2[10]


def test_reproduce_json_has_the_fixed_shape(tmp_path, capsys):
    assert cli.main(["reproduce", "--json", "--long-iterations", "2", "--out", str(tmp_path)]) == 0
    document = json.loads(capsys.readouterr().out)
    assert [row["iteration"] for row in document["iterations"]] == list(range(6))
    for row in document["iterations"]:
        assert set(row["sigma"]) >= {"x", "y", "theta_deg"}
    assert json.loads((tmp_path / "reproduce.json").read_text())["iterations"] == document["iterations"]
    for name in ("fig2_filter_responses.png", "fig5_zpath.png", "fig6_pi_ff_errors.png", "fig7_ilc_errors.png",
                 "learning_curves.png", "long_run.png", "reproduce.md"):
        assert (tmp_path / name).stat().st_size > 0
