"""Per-minibatch gradients of stacked MLPs for the torch trainer (CPU without a compiler, CUDA)."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from dropdagger.novice.mlp import Sizes, layers


def output_gradient(z: torch.Tensor, y: torch.Tensor, scale: torch.Tensor, loss: str,
                    bound: float | None = None) -> torch.Tensor:
    """d/dz of sum_i scale_i * loss(z_i, y_i): MSE averaged over action dimensions (of
    `bound * tanh(z)` where a bound is given), or cross-entropy of logits z against the action
    index y."""
    if loss == "mse" and bound is not None:
        t = torch.tanh(z)
        return (t * bound - y).mul_(2 * bound * scale.unsqueeze(-1) / z.shape[-1]).mul_(1 - t * t)
    if loss == "mse":
        return (z - y).mul_(2 * scale.unsqueeze(-1) / z.shape[-1])
    probs = torch.softmax(z, -1)
    probs.scatter_add_(-1, y.long(), torch.full_like(y, -1.0))
    return probs.mul_(scale.unsqueeze(-1))


def output_loss(z: torch.Tensor, y: torch.Tensor, scale: torch.Tensor, loss: str,
                bound: float | None = None) -> torch.Tensor:
    """sum_i scale_i * loss(z_i, y_i), the function `output_gradient` differentiates."""
    if bound is not None:
        z = torch.tanh(z) * bound
    if loss == "mse":
        return (((z - y) ** 2).mean(-1) * scale).sum()
    nll = -torch.log_softmax(z, -1).gather(-1, y.long())[..., 0]
    return (nll * scale).sum()


def loss_gradient(
    params: torch.Tensor,
    sizes: Sizes,
    x: torch.Tensor,
    y: torch.Tensor,
    scale: torch.Tensor,
    masks: Sequence[torch.Tensor] | None,
    loss: str = "mse",
    bound: float | None = None,
) -> torch.Tensor:
    """Gradient of sum_m sum_i scale[m, i] * loss(f_m(x[m, i]), y[m, i]) with respect to `params`.

    Written out by hand (a plain MLP): autograd's per-op bookkeeping costs more than the
    arithmetic at these sizes. `masks[l]` (M, B, fan_in of layer l) is the scaled dropout
    mask of layer l's input; `bound`: the outputs are `bound * tanh(z)` (NoviceConfig.output_bound).
    """
    weights, inputs, pre = [], [], []
    for layer, (weight, bias) in enumerate(layers(params, sizes)):
        h = x if masks is None else x * masks[layer]
        z = torch.baddbmm(bias, h, weight)
        weights.append(weight)
        inputs.append(h)
        pre.append(z)
        x = torch.relu(z)
    g = output_gradient(pre[-1], y, scale, loss, bound)
    grads: list[torch.Tensor] = []
    for layer in range(len(sizes) - 1, -1, -1):
        grads.append(g.sum(1))
        grads.append(torch.bmm(inputs[layer].transpose(1, 2), g).flatten(1))
        if layer:
            g = torch.bmm(g, weights[layer].transpose(1, 2))
            if masks is not None:
                g = g * masks[layer]
            g = torch.ops.aten.threshold_backward(g, pre[layer - 1], 0)
    return torch.cat(grads[::-1], dim=1)
