"""The dropout novice: gradients, training, batching across runs, sampling, saving."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dropdagger.novice import Novice, NoviceConfig, fit_many, loss_gradient, stacked_forward


def _data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 5))
    return x, np.tanh(x[:, :2] * 0.8 + 0.3 * x[:, 2:4])


def test_hand_written_gradient_matches_autograd() -> None:
    torch.manual_seed(0)
    sizes = [(5, 7), (7, 6), (6, 2)]
    params = torch.randn(3, sum(i * o + o for i, o in sizes), requires_grad=True)
    x, y = torch.randn(3, 4, 5), torch.randn(3, 4, 2)
    valid = torch.tensor([[1, 1, 1, 0], [1, 0, 0, 0], [1, 1, 1, 1]], dtype=torch.float32)
    scale = valid / (valid.sum(1, keepdim=True) * 2)
    masks = [(torch.rand(3, 4, fan_in) < 0.7) / 0.7 for fan_in, _ in sizes]

    def reference() -> torch.Tensor:
        h, offset = x, 0
        for layer, (i, o) in enumerate(sizes):
            w = params[:, offset : offset + i * o].view(-1, i, o)
            offset += i * o
            b = params[:, offset : offset + o].unsqueeze(1)
            offset += o
            h = torch.baddbmm(b, h * masks[layer], w)
            if layer < len(sizes) - 1:
                h = torch.relu(h)
        return (((h - y) ** 2).sum(-1) * scale).sum()

    (expected,) = torch.autograd.grad(reference(), params)
    got = loss_gradient(params.detach(), sizes, x, y, scale, masks)
    torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)


def test_training_fits_a_smooth_function() -> None:
    x, y = _data(2000)
    novice = Novice(5, 2, NoviceConfig(train_epochs=20, dropout=0.05))
    before = np.mean((novice.act(x) - y) ** 2)
    novice.fit(x, y, seed=0)
    after = np.mean((novice.act(x) - y) ** 2)
    assert after < 0.02 < before


def test_batched_training_equals_training_alone() -> None:
    (xa, ya), (xb, yb) = _data(700, 1), _data(333, 2)
    config = NoviceConfig(train_epochs=3, dropout=0.1)
    alone_a, alone_b = Novice(5, 2, config), Novice(5, 2, NoviceConfig(train_epochs=3, dropout=0.05, ensemble_size=3))
    alone_a.fit(xa, ya, seed=11)
    alone_b.fit(xb, yb, seed=12)
    together = [Novice(5, 2, config), Novice(5, 2, NoviceConfig(train_epochs=3, dropout=0.05, ensemble_size=3))]
    fit_many(together, [(xa, ya), (xb, yb)], [11, 12])
    assert torch.equal(together[0].params, alone_a.params)
    assert torch.equal(together[1].params, alone_b.params)


def test_same_seed_same_novice_and_warm_start_continues() -> None:
    x, y = _data(300)
    a, b = Novice(5, 2, NoviceConfig(train_epochs=2)), Novice(5, 2, NoviceConfig(train_epochs=2))
    a.fit(x, y, seed=3)
    b.fit(x, y, seed=3)
    assert torch.equal(a.params, b.params)
    warm = Novice(5, 2, NoviceConfig(train_epochs=2, warm_start=True))
    warm.fit(x, y, seed=3)
    assert torch.equal(warm.params, a.params)  # the first fit starts from scratch either way
    warm.fit(x, y, seed=3)
    a.fit(x, y, seed=3)
    assert not torch.equal(warm.params, a.params)
    assert np.mean((warm.act(x) - y) ** 2) < np.mean((a.act(x) - y) ** 2)


def test_samples_have_spread_only_with_dropout_or_members() -> None:
    x, y = _data(400)
    deterministic = Novice(5, 2, NoviceConfig(train_epochs=2, dropout=0.0))
    deterministic.fit(x, y)
    samples = deterministic.sample(x[:7], 10)
    assert samples.shape == (10, 7, 2)
    np.testing.assert_allclose(samples, np.broadcast_to(deterministic.act(x[:7]), samples.shape), atol=1e-6)

    dropout = Novice(5, 2, NoviceConfig(train_epochs=2, dropout=0.2))
    dropout.fit(x, y)
    mean, std = dropout.predict(x[:7], 200)
    assert mean.shape == std.shape == (7, 2) and np.all(std > 0)

    ensemble = Novice(5, 2, NoviceConfig(train_epochs=2, dropout=0.0, ensemble_size=4))
    ensemble.fit(x, y)
    samples = ensemble.sample(x[:3], 8)
    assert samples.shape == (8, 3, 2)
    assert np.unique(samples[:, 0, 0].round(6)).size == 4  # one value per member
    np.testing.assert_allclose(samples.mean(0), ensemble.act(x[:3]), atol=1e-5)


def test_more_data_less_uncertainty_far_from_it() -> None:
    x, y = _data(1500)
    novice = Novice(5, 2, NoviceConfig(train_epochs=20, dropout=0.1))
    novice.fit(x, y)
    _, near = novice.predict(x[:200], 100)
    _, far = novice.predict(x[:200] * 6.0, 100)
    assert far.mean() > 2 * near.mean()


def test_save_and_load_round_trip(tmp_path) -> None:
    x, y = _data(200)
    novice = Novice(5, 2, NoviceConfig(train_epochs=2, ensemble_size=2, hidden=(8, 8)))
    novice.fit(x, y)
    novice.save(tmp_path / "novice.pt")
    loaded = Novice.load(tmp_path / "novice.pt")
    np.testing.assert_array_equal(loaded.act(x), novice.act(x))
    assert loaded.config == novice.config


@pytest.mark.parametrize("kwargs, match", [
    ({"dropout": 1.0}, "dropout"),
    ({"dropout": -0.1}, "dropout"),
    ({"ensemble_size": 0}, "ensemble_size"),
    ({"train_epochs": 0}, "train_epochs"),
    ({"hidden": ()}, "hidden"),
    ({"learning_rate": 0}, "learning_rate"),
])
def test_bad_config(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        NoviceConfig(**kwargs)


def test_bad_shapes() -> None:
    novice = Novice(5, 2)
    with pytest.raises(ValueError, match=r"\(B, 5\)"):
        novice.act(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="n must be"):
        novice.sample(np.zeros((3, 5)), 0)
    with pytest.raises(ValueError, match="dataset"):
        novice.fit(np.zeros((3, 5)), np.zeros((4, 2)))
