"""The fused GRU recurrence: the numbers of torch.nn.GRU, bf16 within its rounding, and the
fallback where it cannot be built."""

from pathlib import Path

import pytest
import torch
from torch import nn

from escp.algos import EscpConfig
from escp.core import fused_gru
from escp.core.config import replace
from escp.core.nets import ContextEncoder, WindowMLPEncoder, cpu_bf16_available
from escp.errors import ConfigError

needs_kernel = pytest.mark.skipif(
    fused_gru.kernel() is None, reason=f"no fused GRU kernel: {fused_gru.kernel_unavailable()}"
)
needs_bf16 = pytest.mark.skipif(not cpu_bf16_available(), reason="no bf16 matrix units")


def _encoder(bf16=False, seed=0):
    torch.manual_seed(seed)
    return ContextEncoder(features=11, pre_hidden=24, gru_hidden=16, latent_dim=3, bf16=bf16)


def _windows(batch=9, steps=7, seed=1):
    return torch.randn(batch, steps, 11, generator=torch.Generator().manual_seed(seed)) * 2


def _loss_and_grads(encoder, windows, fused: bool, monkeypatch):
    if not fused:  # the reference: torch.nn.GRU's own forward and backward
        monkeypatch.setattr(fused_gru, "uses_kernel", lambda gru, inputs: False)
    encoder.zero_grad()
    z, next_z = encoder.pair(windows)
    weights = torch.linspace(-1, 1, z.numel()).view_as(z)
    (z * weights).sum().backward()
    monkeypatch.undo()
    return z.detach(), next_z, {name: p.grad.clone() for name, p in encoder.named_parameters()}


@needs_kernel
def test_the_fused_recurrence_gives_nn_grus_latents_and_gradients(monkeypatch):
    encoder, windows = _encoder(), _windows()
    assert fused_gru.uses_kernel(encoder.gru, windows)
    z_ref, next_ref, grads_ref = _loss_and_grads(encoder, windows, False, monkeypatch)
    z, next_z, grads = _loss_and_grads(encoder, windows, True, monkeypatch)
    torch.testing.assert_close(z, z_ref, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(next_z, next_ref, rtol=1e-5, atol=1e-6)
    assert set(grads) == set(grads_ref)
    for name in grads:
        torch.testing.assert_close(grads[name], grads_ref[name], rtol=1e-4, atol=1e-6)
    assert grads["gru.weight_hh_l0"].abs().sum() > 0  # the recurrence's own weights learn


def _episode_pair_and_grads(encoder, windows, valid, start, fused: bool, monkeypatch):
    if not fused:  # the reference: the valid rows moved to the front, through nn.GRU
        monkeypatch.setattr(fused_gru, "uses_kernel", lambda gru, inputs: False)
    encoder.zero_grad()
    z, next_z = encoder.pair_from(windows, valid, start)
    weights = torch.linspace(-1, 1, z.numel()).view_as(z)
    (z * weights).sum().backward()
    monkeypatch.undo()
    return z.detach(), next_z, {name: p.grad.clone() for name, p in encoder.named_parameters()}


@needs_kernel
def test_the_fused_recurrence_from_a_stored_state_holds_the_rows_before_the_episode(
    monkeypatch,
):
    """osi's and dm's paper form: each window from the state stored with its first row, over
    the rows of its own episode only (a suffix; the state before the episode's first row is
    zero). The kernel holds the state over the rows before it; nn.GRU reads the valid rows
    moved to the front: the same latents and gradients."""
    encoder, windows = _encoder(seed=5), _windows(seed=6)  # 9 windows of 7 rows
    count = torch.tensor([7, 7, 6, 3, 1, 2, 7, 5, 4])  # rows of the transition's own episode
    valid = torch.arange(7) >= (7 - count)[:, None]
    start = torch.randn(9, 16, generator=torch.Generator().manual_seed(7))
    start = start * valid[:, :1]  # a window that reaches before the episode starts it at zero
    z_ref, next_ref, grads_ref = _episode_pair_and_grads(
        encoder, windows, valid, start, False, monkeypatch
    )
    z, next_z, grads = _episode_pair_and_grads(encoder, windows, valid, start, True, monkeypatch)
    torch.testing.assert_close(z, z_ref, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(next_z, next_ref, rtol=1e-5, atol=1e-6)
    for name in grads:
        torch.testing.assert_close(grads[name], grads_ref[name], rtol=1e-4, atol=1e-6)
    with torch.no_grad():  # and the window's first row, where it is valid, starts from `start`
        assert not torch.allclose(encoder.pair_from(windows, valid, start * 0)[0][0], z[0])


@needs_kernel
def test_the_fused_recurrence_matches_at_saturated_gates(monkeypatch):
    """Large inputs drive the gates to 0 and 1, where exp over- and underflows."""
    encoder, windows = _encoder(seed=3), _windows(seed=4) * 40
    z_ref, _, grads_ref = _loss_and_grads(encoder, windows, False, monkeypatch)
    z, _, grads = _loss_and_grads(encoder, windows, True, monkeypatch)
    torch.testing.assert_close(z, z_ref, rtol=1e-5, atol=1e-6)
    for name in grads:
        assert torch.isfinite(grads[name]).all()
        torch.testing.assert_close(grads[name], grads_ref[name], rtol=1e-4, atol=1e-5)


@needs_kernel
def test_a_nan_stays_a_nan_in_its_own_window(monkeypatch):
    """The clamp inside the kernel's exp must not turn a NaN into a finite gate: the learner
    skips an update whose loss is not finite (escp/learner/sac.py), and a window's NaN must not
    reach others."""
    encoder, windows = _encoder(), _windows()
    windows[2, 3, 5] = float("nan")
    z_ref, _, _ = _loss_and_grads(encoder, windows, False, monkeypatch)
    z, _, _ = _loss_and_grads(encoder, windows, True, monkeypatch)
    assert torch.isnan(z[2]).all() and torch.isnan(z_ref[2]).all()
    others = [row for row in range(len(z)) if row != 2]
    torch.testing.assert_close(z[others], z_ref[others], rtol=1e-5, atol=1e-6)


@needs_kernel
@needs_bf16
def test_bf16_products_stay_within_bf16_rounding_of_fp32(monkeypatch):
    windows = _windows(batch=64, steps=16)
    z_ref, _, grads_ref = _loss_and_grads(_encoder(), windows, False, monkeypatch)
    z, _, grads = _loss_and_grads(_encoder(bf16=True), windows, True, monkeypatch)
    assert (z - z_ref).abs().max() < 0.02
    assert (z - z_ref).abs().max() > 0  # bf16 really ran
    for name in grads:
        scale = grads_ref[name].abs().max()
        assert (grads[name] - grads_ref[name]).abs().max() < 0.05 * scale, name


def test_without_gradient_the_encoder_is_nn_gru_itself():
    encoder, windows = _encoder(), _windows()
    with torch.no_grad():
        assert not fused_gru.uses_kernel(encoder.gru, windows)
        z = encoder.last(windows)
        reference = encoder._latent(encoder.gru(encoder.pre(windows))[1][0])
    torch.testing.assert_close(z, reference)


def test_where_the_kernel_cannot_be_built_training_falls_back_to_nn_gru_and_says_why(
    monkeypatch,
):
    monkeypatch.setattr(fused_gru, "_build", lambda: (None, "CalledProcessError: no compiler"))
    fused_gru.kernel.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="no compiler.*torch.nn.GRU"):
            assert fused_gru.kernel() is None
        encoder, windows = _encoder(), _windows()
        assert not fused_gru.uses_kernel(encoder.gru, windows)
        z, _ = encoder.pair(windows)
        z.sum().backward()
        assert encoder.gru.weight_hh_l0.grad.abs().sum() > 0
    finally:
        monkeypatch.undo()
        fused_gru.kernel.cache_clear()


def test_final_state_is_the_state_nn_gru_ends_in():
    torch.manual_seed(0)
    gru = nn.GRU(5, 4, batch_first=True)
    inputs = torch.randn(3, 6, 5, requires_grad=True)
    torch.testing.assert_close(
        fused_gru.final_state(gru, inputs), gru(inputs)[1][0], rtol=1e-5, atol=1e-6
    )


@needs_bf16
def test_the_mlp_encoder_trains_in_bf16_and_acts_in_fp32():
    torch.manual_seed(0)
    encoder = WindowMLPEncoder(features=11, history=7, hidden=(32, 16), latent_dim=3, bf16=True)
    windows = _windows()
    z = encoder.last(windows)
    assert z.dtype == torch.float32
    with torch.no_grad():
        acting = encoder.last(windows)
        exact = torch.tanh(encoder.net(windows.flatten(1)))
    torch.testing.assert_close(acting, exact)
    assert 0 < (z.detach() - exact).abs().max() < 0.02


def test_precision_accepts_fp32_and_bf16_only():
    assert EscpConfig().precision == "bf16"
    assert replace(EscpConfig(), precision="fp32").precision == "fp32"
    with pytest.raises(ConfigError, match="precision.*fp32.*bf16"):
        replace(EscpConfig(), precision="fp16")


def test_bf16_on_a_cpu_without_bf16_units_says_so_and_trains_in_fp32(monkeypatch, tmp_path, capsys):
    import escp.runs.train as train_module
    from escp.algos import encoders
    from escp.algos.presets import preset

    monkeypatch.setattr(encoders, "cpu_bf16_available", lambda: False)
    built, real = [], train_module.make_trainer

    def make_trainer(*args):
        built.append(real(*args))
        return built[-1]

    monkeypatch.setattr(train_module, "make_trainer", make_trainer)
    config = replace(preset("quick", "gridworld", total_steps=300), precision="bf16")
    train_module.train(config, tmp_path / "run", progress=False)
    assert "no bf16 matrix units" in capsys.readouterr().err
    assert built[0].learner.context.encoder.bf16 is False


@needs_bf16
def test_bf16_where_the_cpu_has_it_reaches_the_encoder(tmp_path, capsys):
    from escp.algos import make_trainer
    from escp.algos.presets import preset

    config = replace(preset("quick", "gridworld"), precision="bf16")
    trainer = make_trainer(config, tmp_path / "run", progress=False)
    assert capsys.readouterr().err == ""
    assert trainer.learner.context.encoder.bf16 is True


@needs_kernel
def test_a_finished_build_is_loaded_as_it_is_without_torchs_builder(monkeypatch):
    """A new clone's .venv finds the build another checkout made: torch's load() would ask ninja,
    and rebuild for headers at another path (a minute); a build under way (its lock) waits."""
    import torch.utils.cpp_extension as cpp_extension

    def builder(**kwargs):
        raise RuntimeError("torch's load() was called")

    monkeypatch.setattr(cpp_extension, "load", builder)
    fused_gru._build.cache_clear()
    try:
        module, reason = fused_gru._build()
        assert module is not None and reason == "", reason
        assert Path(module.__file__).name == f"{fused_gru.NAME}.so"
        folder = Path(module.__file__).parent
        monkeypatch.setattr(Path, "exists", lambda p: p == folder / "lock" or p.suffix == ".so")
        fused_gru._build.cache_clear()
        assert fused_gru._build() == (None, 'RuntimeError: ["torch\'s load() was called"]')
    finally:
        monkeypatch.undo()
        fused_gru._build.cache_clear()
