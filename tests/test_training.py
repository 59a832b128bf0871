"""Novice training: the native kernel against the torch trainer and torch.optim.Adam, the
counter-based streams, schedules, and what makes a result independent of batching."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dropdagger.novice import Novice, NoviceConfig, fit_many, native, streams, training

needs_native = pytest.mark.skipif(not native.available(), reason="no C++ compiler for the native kernel")


def _data(n: int, obs: int = 5, act: int = 2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, obs))
    return x, np.tanh(x[:, :act] * 0.8 + 0.3 * x[:, -act:])


def _fit(config: NoviceConfig, data, seed: int, trainer: str, monkeypatch, obs: int = 5, act: int = 2) -> Novice:
    monkeypatch.setattr(training, "trainer_for", lambda cfg: trainer)
    novice = Novice(obs, act, config, seed=seed)
    assert novice.fit(*data, seed=seed) == trainer
    return novice


@needs_native
@pytest.mark.parametrize("config", [
    NoviceConfig(hidden=(8, 7), dropout=0.2, train_epochs=3, batch_size=8),
    NoviceConfig(hidden=(16, 17), dropout=0.0, train_steps=40, batch_size=5),
    NoviceConfig(hidden=(20,), dropout=0.1, ensemble_size=3, train_epochs=2, batch_size=16),
    NoviceConfig(hidden=(9, 9), dropout=0.1, loss="cross_entropy", train_epochs=2, batch_size=8),
    NoviceConfig(hidden=(8, 7), dropout=0.2, dropout_inputs=False, train_epochs=3, batch_size=8),
], ids=["dropout", "no-dropout-steps", "bootstrap-ensemble", "cross-entropy", "hidden-only-dropout"])
def test_native_and_torch_trainers_agree(config: NoviceConfig, monkeypatch) -> None:
    x, y = _data(157)
    if config.loss == "cross_entropy":
        y = (x[:, 0] > 0).astype(int) + (x[:, 1] > 0.5).astype(int)
    act = 3 if config.loss == "cross_entropy" else 2
    a = _fit(config, (x, y), 4, "native", monkeypatch, act=act)
    b = _fit(config, (x, y), 4, "torch", monkeypatch, act=act)
    start = Novice(5, act, config, seed=4).params
    assert (a.params - start).abs().max() > 1e-2  # it trained
    torch.testing.assert_close(a.params, b.params, rtol=1e-4, atol=2e-5)


@needs_native
def test_native_trainer_equals_autograd_and_torch_adam(monkeypatch) -> None:
    """The kernel's hand-written backward and Adam against nn.Linear, autograd and
    torch.optim.Adam on the same minibatches and dropout masks (from `streams`)."""
    cfg = NoviceConfig(hidden=(7, 6), dropout=0.2, dropout_inputs=True, train_epochs=3, batch_size=4,
                       learning_rate=1e-2, weight_decay=1e-3)  # masks on every layer, the 5 inputs too
    x, y = _data(23, act=3)
    trained = _fit(cfg, (x, y), 5, "native", monkeypatch, act=3)
    novice = Novice(5, 3, cfg, seed=5)
    sizes = novice.sizes
    xn = ((torch.tensor(x, dtype=torch.float32) - trained.obs_mean) / trained.obs_std)
    yt = torch.tensor(y, dtype=torch.float32)
    flat = novice.params[0].clone().requires_grad_(True)
    optimiser = torch.optim.Adam([flat], lr=cfg.learning_rate, betas=cfg.betas, eps=1e-8, weight_decay=cfg.weight_decay)
    mask_key, order_key, _ = streams.model_keys(5, 0)
    keep = np.float32(1 - cfg.dropout)
    threshold = streams.keep_threshold(keep)
    t = 0
    for epoch in range(cfg.train_epochs):
        order = streams.pass_order(order_key, epoch, len(x))
        for start in range(0, len(x), cfg.batch_size):
            rows = order[start : start + cfg.batch_size]
            h, offset = xn[rows], 0
            for layer, (fan_in, fan_out) in enumerate(sizes):
                seed = streams.stream_seeds(mask_key, np.array([t * streams.LAYER_SLOTS + layer]))[0]
                bits = streams.bits(seed, cfg.batch_size * fan_in).reshape(cfg.batch_size, fan_in)[: len(rows)]
                mask = torch.tensor(bits < threshold).float() * (1 / keep)
                linear = torch.nn.functional.linear
                weight = flat[offset : offset + fan_in * fan_out].view(fan_in, fan_out)
                bias = flat[offset + fan_in * fan_out : offset + fan_in * fan_out + fan_out]
                offset += fan_in * fan_out + fan_out
                h = linear(h * mask, weight.T, bias)
                if layer < len(sizes) - 1:
                    h = torch.relu(h)
            loss = torch.nn.functional.mse_loss(h, yt[rows])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            t += 1
    torch.testing.assert_close(trained.params[0], flat.detach(), rtol=1e-5, atol=1e-6)


@needs_native
def test_threads_and_batching_do_not_change_a_result() -> None:
    config = NoviceConfig(hidden=(16, 8), dropout=0.1, train_epochs=2, batch_size=8)
    datasets = [_data(n, seed=n) for n in (120, 75, 33)]
    alone = []
    for i, data in enumerate(datasets):
        novice = Novice(5, 2, config)
        fit_many([novice], [data], [i], threads=1)
        alone.append(novice.params)
    together = [Novice(5, 2, config) for _ in datasets]
    fit_many(together, datasets, [0, 1, 2], threads=2)
    for a, b in zip(alone, together):
        assert torch.equal(a, b.params)


def test_a_fixed_number_of_updates_reads_another_epoch_as_a_step(monkeypatch) -> None:
    """train_steps = k is k minibatch updates whatever the data size; train_epochs passes."""
    counted = []
    real = training._fit_torch

    def counting(first, rows, params):
        counted.extend(r.total for r in rows)
        return real(first, rows, params)

    monkeypatch.setattr(training, "trainer_for", lambda cfg: "torch")
    monkeypatch.setattr(training, "_fit_torch", counting)
    for n in (10, 100):
        Novice(5, 2, NoviceConfig(hidden=(4,), train_steps=7, batch_size=8)).fit(*_data(n))
        Novice(5, 2, NoviceConfig(hidden=(4,), train_epochs=2, batch_size=8)).fit(*_data(n))
    assert counted == [7, 2 * 2, 7, 2 * 13]


def test_streams_agree_across_implementations() -> None:
    seeds = np.array([0, 1, 2**31, 2**32 - 1], dtype=np.uint32)
    numpy_bits = streams.bits(seeds, 50)
    index = torch.arange(50, dtype=torch.int64) * streams.GOLDEN32
    torch_bits = streams.fmix32_torch((torch.tensor(seeds.astype(np.int64))[:, None] + index) & streams.MASK32)
    np.testing.assert_array_equal(numpy_bits, torch_bits.numpy())
    assert streams.splitmix64(0) == 0xE220A8397B1DCDAF  # SplitMix64's first output from state 0
    order = streams.pass_order(123, 4, 1000)
    assert sorted(order) == list(range(1000)) and not np.array_equal(order, np.arange(1000))
    assert not np.array_equal(order, streams.pass_order(123, 5, 1000))
    rows = streams.bootstrap_rows(9, 1000)
    assert rows.min() >= 0 and rows.max() < 1000 and 550 < len(np.unique(rows)) < 720  # ~63% distinct
    keep = streams.keep_threshold(0.95) / 2**32
    assert abs(keep - 0.95) < 1e-7
    assert abs((streams.bits(np.uint32(7), 200_000) < streams.keep_threshold(0.95)).mean() - 0.95) < 0.003


def test_divergence_is_an_error_not_silent() -> None:
    x, y = _data(64)
    novice = Novice(5, 2, NoviceConfig(hidden=(8,), train_epochs=3, learning_rate=1e12))
    with pytest.raises(ValueError, match=r"diverged.*learning_rate=1000000000000\.0"):
        novice.fit(x, y * 1e6)


def test_trainer_choice() -> None:
    assert training.trainer_for(NoviceConfig(concrete=True)) == "torch"
    assert training.trainer_for(NoviceConfig(output_bound=1.0)) == "torch"  # the kernel's output layer is linear
    assert training.sampler_for(NoviceConfig(output_bound=1.0)) == ("native" if native.available() else "torch")
    assert training.trainer_for(dataclasses.replace(NoviceConfig(), device="cuda")) == "torch"
    expected = "native" if training.preferred() else "torch"
    assert training.trainer_for(NoviceConfig()) == expected


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_trainer_agrees_with_the_cpu() -> None:
    x, y = _data(200)
    config = NoviceConfig(hidden=(16, 16), train_epochs=2)
    cpu, gpu = Novice(5, 2, config), Novice(5, 2, dataclasses.replace(config, device="cuda"))
    cpu.fit(x, y, seed=1)
    gpu.fit(x, y, seed=1)
    torch.testing.assert_close(cpu.params, gpu.params, rtol=1e-4, atol=2e-5)


@pytest.mark.parametrize("members, inputs", [(1, True), (3, True), (1, False)])
def test_native_samples_equal_the_torch_samples(members: int, inputs: bool) -> None:
    from dropdagger.novice.mlp import hashed_samples

    x, y = _data(70)
    novice = Novice(5, 2, NoviceConfig(hidden=(16, 8), dropout=0.2, ensemble_size=members, train_epochs=2,
                                       dropout_inputs=inputs), seed=1)
    novice.fit(x, y)
    novice.reseed(3)
    samples = novice.sample(x, 13)
    expected = hashed_samples(novice.params, novice.sizes, novice._inputs(x), novice.keep_probabilities(), 13,
                              novice.sample_key, 0, novice.config.batch_size)
    np.testing.assert_allclose(samples, expected.double().numpy(), atol=1e-6)
    assert samples.std(0).mean() > 0.01
    novice.reseed(3)
    np.testing.assert_array_equal(novice.sample(x, 13), samples)  # a reseed replays the stream
    assert not np.array_equal(novice.sample(x, 13), samples)  # the next call draws afresh


def test_sample_counts_are_bounded() -> None:
    novice = Novice(5, 2, NoviceConfig(hidden=(4,)))
    with pytest.raises(ValueError, match=r"n must be an integer in \[1, 10000\], got 10000000"):
        novice.sample(np.zeros((3, 5)), 10_000_000)


def test_one_switch_turns_every_compiled_part_off(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DROPDAGGER_COMPILED", "0")
    native.available.cache_clear()
    try:
        assert not native.available()
        assert training.trainer_for(NoviceConfig()) == "torch"
    finally:
        native.available.cache_clear()  # recomputed with the environment monkeypatch restores


def test_a_run_resumes_only_under_the_trainer_its_records_name(tmp_path, monkeypatch) -> None:
    from dropdagger import experts, rules
    from dropdagger.loop import dagger
    from dropdagger.loop.runs import RunFolderError

    config = dagger.DaggerConfig(epochs=2, episodes=1, eval_episodes=1, novice=NoviceConfig(train_epochs=1))
    expert = experts.load("dubins_room")
    trains = dagger._train

    def one_epoch_then_stop(runs, epoch):
        if epoch > 0:
            raise KeyboardInterrupt  # the process stops after its first checkpoint
        return trains(runs, epoch)

    def use(trainer: str) -> None:  # the trainer this process would pick
        monkeypatch.setattr(training, "trainer_for", lambda cfg: trainer)
        monkeypatch.setattr(dagger, "trainer_for", lambda cfg: trainer)

    use("torch")
    monkeypatch.setattr(dagger, "_train", one_epoch_then_stop)
    with pytest.raises(KeyboardInterrupt):
        dagger.run("dubins_room/exit", expert, rules.BehaviorCloning(), config, seed=0, out=tmp_path)
    monkeypatch.setattr(dagger, "_train", trains)
    use("native")
    with pytest.raises(RunFolderError, match="trained with the 'torch' trainer, but this process would train with "
                                             "'native'.*DROPDAGGER_TRAINER=torch"):
        dagger.run("dubins_room/exit", expert, rules.BehaviorCloning(), config, seed=0, out=tmp_path)
    use("torch")
    records = dagger.run("dubins_room/exit", expert, rules.BehaviorCloning(), config, seed=0, out=tmp_path)
    assert [r["trainer"] for r in records] == ["torch", "torch"]
    use("native")  # a finished run opens under any trainer (nothing is trained)
    assert len(dagger.run("dubins_room/exit", expert, rules.BehaviorCloning(), config, seed=0, out=tmp_path)) == 2


@needs_native
def test_every_kernel_build_agrees_with_the_torch_trainer(monkeypatch) -> None:
    """Each register blocking (the AVX-512 one, the AVX2 one, the generic one) on this CPU's
    instructions: the same sums in the same order, so results agree with torch as the default does."""
    config = NoviceConfig(hidden=(17, 33), dropout=0.1, train_epochs=2, batch_size=13)
    x, y = _data(90, act=3)
    reference = _fit(config, (x, y), 2, "torch", monkeypatch, act=3)
    trained = {}
    for variant in native.VARIANTS:
        monkeypatch.setenv("DROPDAGGER_KERNEL_VARIANT", variant)
        native.library.cache_clear()
        try:
            trained[variant] = _fit(config, (x, y), 2, "native", monkeypatch, act=3).params
        finally:
            native.library.cache_clear()
        torch.testing.assert_close(trained[variant], reference.params, rtol=1e-4, atol=2e-5)
    torch.testing.assert_close(trained["generic"], trained["avx512"], rtol=1e-5, atol=1e-6)


def test_kernel_build_follows_the_resolved_target(monkeypatch) -> None:
    from dropdagger.tasks import compiled

    for found, expected in (({"avx2", "fma", "avx512f"}, "avx512"), ({"avx2", "fma"}, "avx2"), ({"avx2"}, "generic"),
                            (set(), "generic")):
        monkeypatch.setattr(compiled, "features", lambda cxx=None, flags=(), found=found: frozenset(found))
        assert native.variant() == expected
    monkeypatch.setenv("DROPDAGGER_KERNEL_VARIANT", "avx512")
    assert native.variant() == "avx512"
    monkeypatch.setenv("DROPDAGGER_KERNEL_VARIANT", "avx1024")
    with pytest.raises(ValueError, match="DROPDAGGER_KERNEL_VARIANT must be one of"):
        native.variant()


@needs_native
def test_the_trainer_is_the_kernel_where_it_passes_its_self_check_never_a_timing(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("DROPDAGGER_CACHE", str(tmp_path))
    training.self_check.cache_clear()
    try:
        assert training.preferred() and training.trainer_for(NoviceConfig()) == "native"
        assert not list((tmp_path / "kernels").glob("*.json")), "the choice writes nothing to the cache"
        # A kernel that trains to other weights than the torch trainer's is not used.
        wrong = training._fit_native
        monkeypatch.setattr(training, "_fit_native", lambda *a: wrong(*a) + 1e-3)
        training.self_check.cache_clear()
        with pytest.warns(RuntimeWarning, match="differs from the torch trainer"):
            assert not training.preferred()
        assert training.trainer_for(NoviceConfig()) == "torch"
        monkeypatch.setenv("DROPDAGGER_TRAINER", "native")
        assert training.preferred()
        monkeypatch.setenv("DROPDAGGER_TRAINER", "cuda")
        with pytest.raises(ValueError, match="DROPDAGGER_TRAINER must be"):
            training.preferred()
    finally:
        training.self_check.cache_clear()


def test_hidden_only_dropout_leaves_the_observations_whole() -> None:
    """dropout_inputs=False: the first layer's rate is 0, so a novice whose first layer reads
    one observation alone gives samples that never drop it (with dropout on the inputs, some do)."""
    x, y = _data(300)
    spreads = {}
    for inputs in (True, False):
        novice = Novice(5, 2, NoviceConfig(hidden=(16,), dropout=0.3, dropout_inputs=inputs, train_epochs=2), seed=2)
        novice.fit(x, y)
        assert novice.dropout_rates()[0, 0] == (0.3 if inputs else 0.0) and novice.dropout_rates()[0, 1] == 0.3
        with torch.no_grad():  # the second layer reads nothing, so the output is the first layer's unit 0 alone
            novice.params[:, 5 * 16 + 16:] = 0.0
            novice.params[:, : 5 * 16 + 16] = 0.0  # first layer's weights and biases
            novice.params[:, 0] = 1.0  # observation 0 -> hidden unit 0
            novice.params[:, 5 * 16 + 16] = 1.0  # hidden unit 0 -> action 0, bias 0
        samples = novice.sample(np.full((1, 5), 10.0), 400)[:, 0, 0]
        spreads[inputs] = float(np.mean(samples == 0.0))
    assert abs(spreads[False] - 0.3) < 0.07 and abs(spreads[True] - 0.51) < 0.07  # 1 - 0.7 and 1 - 0.7 ** 2


def test_a_bounded_novice_stays_in_its_bound_and_trains_through_tanh() -> None:
    x, y = _data(400)
    novice = Novice(5, 2, NoviceConfig(hidden=(32, 32), train_epochs=40, output_bound=0.5), seed=1)
    assert novice.fit(x, 0.8 * y, seed=3) == "torch"
    target = np.clip(0.8 * y, -0.5, 0.5)
    assert np.abs(novice.sample(x * 5.0, 20)).max() <= 0.5 and np.abs(novice.act(x * 5.0)).max() <= 0.5
    assert np.mean((novice.act(x) - target) ** 2) < 0.01
