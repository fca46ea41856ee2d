"""The ANN core: transfer function against the paper's formula by hand, genome layout, batching."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from controller_node import GenomeError, GenomeLayout, Network, load_genome_file, transfer


def paper_f(x, a, b):
    """Paper eq. 10 literally."""
    return 1 / (1 + math.exp(-x / a - b)) + 1 / (1 + math.exp(-x / a + b)) - 1


@pytest.mark.parametrize("beta", [0.0, 0.5, 5.0, 10.0, -3.0])
def test_transfer_zero_at_zero_and_odd(beta):
    assert transfer(0.0, 0.7, beta) == 0.0
    x = np.linspace(-3, 3, 121)
    np.testing.assert_array_equal(transfer(-x, 0.3, beta), -transfer(x, 0.3, beta))
    y = transfer(np.linspace(-1e3, 1e3, 2001), 0.1, beta)
    assert np.all(np.abs(y) <= 1.0)


def test_transfer_matches_fig7_by_hand():
    a, b = 0.1, 5.0

    # Hand values from eq. 10: f(0.1) = s(6) + s(-4) - 1, f(0.5) = s(10) + s(0) - 1, ...
    def s(z):
        return 1 / (1 + math.exp(-z))

    hand = {
        0.1: s(6) + s(-4) - 1,
        0.25: s(7.5) + s(-2.5) - 1,
        0.5: s(10) + 0.5 - 1,
        0.75: s(12.5) + s(2.5) - 1,
        1.0: s(15) + s(5) - 1,
    }
    for x, v in hand.items():
        assert transfer(x, a, b) == pytest.approx(v, abs=1e-12)
        assert transfer(x, a, b) == pytest.approx(paper_f(x, a, b), abs=1e-12)
    # Fig. 7's shape: a flat middle near 0, a step to 1/2 around x = a*b = 0.5, then to 1.
    assert abs(transfer(0.1, a, b)) < 0.02
    assert transfer(0.5, a, b) == pytest.approx(0.5, abs=1e-4)
    assert 0.26 < transfer(0.4, a, b) < 0.27 and 0.73 < transfer(0.6, a, b) < 0.74  # s(-1), s(1)
    assert transfer(1.0, a, b) > 0.99
    assert (
        transfer(0.3, a, b) == pytest.approx(paper_f(0.3, a, b), abs=1e-12)
        and transfer(0.3, a, b) < 0.14
    )


def test_layout_sizes():
    assert GenomeLayout(2).size == 25 + 10 + 2 == 37  # 5-5-2 (paper Table 2)
    assert GenomeLayout(3).size == 49 + 21 + 2
    assert GenomeLayout(5).size == 121 + 55 + 2
    lay = GenomeLayout(2)
    g = np.arange(37.0) + 1
    W1, W2, a, b = lay.split(g[None])
    assert W1[0, 1, 2] == g[1 * 5 + 2] and W2[0, 1, 3] == g[25 + 1 * 5 + 3]
    assert a[0] == 36.0 and b[0] == 37.0


def test_network_by_hand_one_weight():
    # Only W1[0, 0] = 2 (theta_1 -> hidden 0) and W2[1, 0] = 3 (hidden 0 -> output 2).
    lay = GenomeLayout(2)
    g = lay.zeros(alpha=0.5, beta=1.0)
    g[0] = 2.0
    g[25 + 1 * 5 + 0] = 3.0
    net = Network(2, g)
    theta = np.array([[0.2, -0.1]])
    h0 = paper_f(2.0 * 0.2, 0.5, 1.0)
    expected = [0.0, math.radians(30) * paper_f(3.0 * h0, 0.5, 1.0)]
    np.testing.assert_allclose(net.targets(theta, np.zeros((1, 2)))[0], expected, atol=1e-12)


def test_zero_weights_give_zero_targets():
    lay = GenomeLayout(3)
    net = Network(3, np.stack([lay.zeros(0.3, b) for b in (0.0, 2.0, 7.0)]))
    rng = np.random.default_rng(0)
    out = net.targets(rng.normal(size=(3, 3)), rng.normal(size=(3, 3)) * 5)
    assert np.array_equal(out, np.zeros((3, 3)))


def test_outputs_within_30_degrees():
    lay = GenomeLayout(2)
    rng = np.random.default_rng(1)
    g = lay.random(rng, 50) * 5
    g[:, lay.alpha_index] = 0.05
    out = Network(2, g).targets(rng.normal(size=(50, 2)) * 10, rng.normal(size=(50, 2)) * 100)
    assert np.all(np.abs(out) <= math.radians(30))


def test_batch_size_does_not_change_a_genomes_output():
    lay = GenomeLayout(5)
    rng = np.random.default_rng(2)
    g = lay.random(rng, 40)
    th, om = rng.normal(size=(40, 5)), rng.normal(size=(40, 5))
    full = Network(5, g).targets(th, om)
    for k in (0, 13, 39):
        assert np.array_equal(
            Network(5, g[k : k + 1]).targets(th[k : k + 1], om[k : k + 1])[0], full[k]
        )


@pytest.mark.parametrize(
    "bad, words",
    [
        (np.zeros(36), "36 values"),
        (np.r_[np.zeros(35), np.nan, 0.0], "non-finite"),
        (np.r_[np.zeros(35), 1.0, np.inf], "non-finite"),
        (np.r_[np.zeros(35), 0.0, 1.0], "alpha"),
        (np.r_[np.zeros(35), -1.0, 1.0], "alpha must be > 0"),
        ("abc", "not a list of numbers"),
    ],
)
def test_bad_genomes_are_refused_with_reason(bad, words):
    with pytest.raises(GenomeError, match=words):
        GenomeLayout(2).validate(bad)


def test_genome_file_errors(tmp_path):
    with pytest.raises(GenomeError, match="does not exist"):
        load_genome_file(tmp_path / "none.json")
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(GenomeError, match="not valid JSON"):
        load_genome_file(p)
    p.write_text(json.dumps({"joints": 2, "genome": [0.0] * 10}))
    with pytest.raises(GenomeError, match="needs 37"):
        load_genome_file(p)
    p.write_text(json.dumps({"genome": [0.0] * 37}))
    with pytest.raises(GenomeError, match="'joints'"):
        load_genome_file(p)


@pytest.mark.parametrize(
    "value, words",
    [
        ("0.5", "not a number"),
        (True, "not a number"),
        (1e308, "outside its bounds"),
        (-5.5, "outside its bounds"),
    ],
)
def test_genome_files_are_plain_numbers_within_bounds(tmp_path, value, words):
    from controller_node import GenomeError, GenomeLayout, load_genome_file

    genome = GenomeLayout(2).zeros().tolist()
    genome[3] = value
    p = tmp_path / "g.json"
    p.write_text(json.dumps({"joints": 2, "genome": genome}))
    with pytest.raises(GenomeError, match=words) as err:
        load_genome_file(p)
    assert "\n" not in str(err.value) and "np." not in str(err.value)


def test_genome_messages_show_plain_numbers():
    from controller_node import GenomeError, GenomeLayout

    layout = GenomeLayout(2)
    g = layout.zeros(alpha=1.0)
    g[layout.alpha_index] = 0.0
    with pytest.raises(GenomeError, match=r"alpha = 0\.0 at") as err:
        layout.validate(g)
    assert "np.float64" not in str(err.value)
