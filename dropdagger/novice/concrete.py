"""Concrete Dropout (Gal, Hron and Kendall, 2017): each layer's dropout rate learned with the weights."""

from __future__ import annotations

import torch

from dropdagger.novice.config import NoviceConfig
from dropdagger.novice.gradients import output_loss
from dropdagger.novice.mlp import Sizes, layers, param_count


class ConcreteStep:
    """Gradient of the data loss plus Concrete Dropout's regularisers, by autograd.

    The parameter rows end with one dropout logit per layer. Masks are relaxed Bernoulli
    draws z = 1 - sigmoid((logit(p) + logit(u)) / temperature) from uniforms u; the
    regulariser per model (N its dataset size) is, summed over layers,
    l^2 / N * |W|^2 / (1 - p) + 2 / (tau N) * fan_in * (p log p + (1 - p) log(1 - p)).
    """

    def __init__(self, sizes: Sizes, cfg: NoviceConfig, n_model: torch.Tensor) -> None:
        self.sizes, self.loss, self.temperature = sizes, cfg.loss, cfg.concrete_temperature
        self.n_params = param_count(sizes)
        n = n_model.double()
        self.weight_reg = (cfg.concrete_length_scale**2 / n).float()[:, None]
        self.rate_reg = (2.0 / (cfg.concrete_precision * n)).float()[:, None]
        self.fan_in = torch.tensor([float(i) for i, _ in sizes], device=n_model.device)

    def gradient(self, params: torch.Tensor, x: torch.Tensor, y: torch.Tensor, scale: torch.Tensor,
                 noise: list[torch.Tensor]) -> torch.Tensor:
        """For the models of `params` (the leading rows still training); `noise[l]` are the
        uniforms in (0, 1) of layer l's relaxed masks."""
        k = len(params)
        params = params.detach().requires_grad_(True)
        weights_flat, logits = params[:, : self.n_params], params[:, self.n_params :]
        p = torch.sigmoid(logits)  # (M, layers)
        h = x
        for layer, (weight, bias) in enumerate(layers(weights_flat, self.sizes)):
            u = noise[layer]
            pl = p[:, layer].view(-1, 1, 1)
            drop = torch.sigmoid((logits[:, layer].view(-1, 1, 1) + torch.log(u) - torch.log1p(-u)) / self.temperature)
            h = torch.baddbmm(bias, h * (1 - drop) / (1 - pl), weight)
            if layer < len(self.sizes) - 1:
                h = torch.relu(h)
        data = output_loss(h, y, scale, self.loss)
        squares = torch.stack([(w**2).sum((1, 2)) for w, _ in layers(weights_flat, self.sizes)], 1)  # (M, layers)
        entropy = p * torch.log(p) + (1 - p) * torch.log1p(-p)
        active = (scale.sum(1) > 0).float()[:, None]  # no regulariser pull on a model without data here
        reg = (self.weight_reg[:k] * squares / (1 - p) + self.rate_reg[:k] * self.fan_in * entropy) * active
        (grad,) = torch.autograd.grad(data + reg.sum(), params)
        return grad
