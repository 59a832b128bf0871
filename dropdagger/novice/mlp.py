"""Stacked MLPs as flat parameter rows: M models' weights in one (M, P) tensor, so that M
models (ensemble members, or many runs' novices) run as one chain of batched matmuls.

A row holds, layer by layer, the weight (fan_in x fan_out, row-major) and then the bias;
the native kernel (kernel.cpp) reads the same layout.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import numpy as np
import torch

Sizes = list[tuple[int, int]]


def layer_sizes(obs_size: int, act_size: int, hidden: Sequence[int]) -> Sizes:
    """(fan_in, fan_out) of every weight layer."""
    sizes = [obs_size, *hidden, act_size]
    return list(zip(sizes[:-1], sizes[1:]))


def param_count(sizes: Sizes) -> int:
    return sum(i * o + o for i, o in sizes)


def init_params(sizes: Sizes, members: int, generator: torch.Generator) -> torch.Tensor:
    """nn.Linear's default init, U(-1/sqrt(fan_in), 1/sqrt(fan_in)), for weights and biases."""
    chunks = []
    for fan_in, fan_out in sizes:
        bound = 1.0 / math.sqrt(fan_in)
        chunks.append((torch.rand(members, fan_in * fan_out + fan_out, generator=generator) * 2 - 1) * bound)
    return torch.cat(chunks, dim=1)


def layers(params: torch.Tensor, sizes: Sizes) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """(weight (M, in, out), bias (M, 1, out)) views of the flat parameters, layer by layer."""
    offset = 0
    for fan_in, fan_out in sizes:
        weight = params[:, offset : offset + fan_in * fan_out].view(-1, fan_in, fan_out)
        offset += fan_in * fan_out
        yield weight, params[:, offset : offset + fan_out].unsqueeze(1)
        offset += fan_out


def stacked_forward(params: torch.Tensor, sizes: Sizes, x: torch.Tensor) -> torch.Tensor:
    """Runs M MLPs on x (M, B, in), dropout off."""
    last = len(sizes) - 1
    for layer, (weight, bias) in enumerate(layers(params, sizes)):
        x = torch.baddbmm(bias, x, weight)
        if layer < last:
            x = torch.relu(x)
    return x


def hashed_samples(
    params: torch.Tensor,
    sizes: Sizes,
    x: torch.Tensor,
    keeps: torch.Tensor,
    n: int,
    key: int,
    call: int,
    block: int,
) -> torch.Tensor:
    """The native kernel's MC-dropout samples (`native.sample`) computed with torch ops (for a
    device, or a machine without a compiler): (n, rows, out), sample i drawn by member
    i % members, masks from `streams` counters ((call * n + i) * blocks + b) on blocks of
    `block` rows."""
    from dropdagger.novice import streams

    rows, members = x.shape[0], params.shape[0]
    blocks = -(-rows // block)
    h = torch.zeros(n, blocks * block, x.shape[1], device=x.device)
    h[:, :rows] = x
    member = torch.arange(n, device=x.device) % members
    counters = ((call * n + np.arange(n, dtype=np.uint64)[:, None]) * blocks
                + np.arange(blocks, dtype=np.uint64)[None, :]).astype(np.uint64)  # (n, blocks)
    last = len(sizes) - 1
    for layer, (weight, bias) in enumerate(layers(params, sizes)):
        fan_in = sizes[layer][0]
        keep = float(keeps[0, layer]) if bool((keeps[:, layer] == keeps[0, layer]).all()) else None
        k = keeps[member, layer].view(-1, 1, 1)
        if keep is None or keep < 1.0:
            seeds = streams.stream_seeds(key, counters.reshape(-1) * np.uint64(streams.LAYER_SLOTS) + np.uint64(layer))
            index = torch.arange(block * fan_in, device=x.device, dtype=torch.int64) * streams.GOLDEN32
            seed = torch.as_tensor(seeds.astype(np.int64), device=x.device)[:, None]
            bits = streams.fmix32_torch((seed + index) & streams.MASK32).view(n, blocks * block, fan_in)
            threshold = torch.tensor([streams.keep_threshold(float(v)) for v in keeps[:, layer]],
                                     device=x.device)[member].view(-1, 1, 1)
            h = h * torch.where(bits < threshold, 1.0 / k, 0.0)
        h = torch.baddbmm(bias[member], h, weight[member])
        if layer < last:
            h = torch.relu(h)
    return h[:, :rows]
