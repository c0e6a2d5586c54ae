"""A gradient in few bytes, for the Ray A3C engine (:mod:`navsuite.learn.a3c_ray`), whose replicas
of the weights all apply every update and so must receive every gradient.

Most of a network's parameters sit in its fully connected layers (the fast net: 1.92 M of its
1.99 M, in the 7488 x 256 layer), and the gradient of a linear layer's weight over a batch of R
rows is a sum of R outer products, ``G = U^T V``: U (R x out) the gradients of the layer's
outputs, V (R x in) its inputs. One A3C update holds a few tens of rows (n_steps decisions in
each of a process's envs, plus a demonstration batch), so ``(U, V)`` says exactly what ``G``
says in R (in + out) numbers instead of in x out: 155 k instead of 1.92 M for 20 rows. Every
other parameter's gradient travels dense.

:class:`LinearFactors` records U and V with module hooks while autograd computes the dense
gradient (which the clipping norm needs), :func:`compress` packs a clipped gradient into one
float32 array, and :func:`expand` rebuilds it. Every replica rebuilds a gradient with the same
single-threaded matrix product from the same bytes, so the replicas apply bit-identical updates.
The rebuilt weight gradient equals autograd's up to float rounding, and the factored weight is
scaled by the clipping coefficient as autograd's is.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from types import TracebackType
from typing import Iterable

import numpy as np
import torch
from torch import nn

ABSENT = -1
"""Layout code of a parameter without a gradient (frozen, or out of the loss)."""
DENSE = 0
"""Layout code of a parameter whose gradient travels element by element. A positive code is the
number of rows of a factored weight gradient."""


@dataclass(frozen=True)
class CompactGradient:
    """One update's gradient: ``layout`` gives, per parameter in the model's order, :data:`ABSENT`,
    :data:`DENSE` or the row count R of a factored weight, and ``values`` holds the dense
    gradients and the factors ``U`` (R x out, clipped) then ``V`` (R x in), end to end. Ray
    sends the array without pickling it element by element."""

    layout: tuple[int, ...]
    values: np.ndarray

    @property
    def nbytes(self) -> int:
        return int(self.values.nbytes)


class LinearFactors:
    """Inside ``with``, the inputs and output gradients of ``model``'s linear layers in every
    forward pass that builds a graph (rollout passes under ``no_grad`` are left out). A pass whose
    output receives no gradient in the backward (not in the loss) contributes nothing, as it
    contributes nothing to autograd's gradient."""

    def __init__(self, model: nn.Module) -> None:
        self.layers = {id(module.weight): module for module in model.modules() if isinstance(module, nn.Linear)}
        self._handles: list = []
        self._inputs: dict[int, list[torch.Tensor]] = {}
        self._grads: dict[int, dict[int, torch.Tensor]] = {}

    def __enter__(self) -> LinearFactors:
        self._inputs = {key: [] for key in self.layers}
        self._grads = {key: {} for key in self.layers}
        self._handles = [module.register_forward_hook(partial(self._record, key)) for key, module in self.layers.items()]
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None) -> None:
        for handle in self._handles:
            handle.remove()
        self._handles = []

    def _record(self, key: int, module: nn.Linear, args: tuple[torch.Tensor, ...], output: torch.Tensor) -> None:
        if not output.requires_grad:
            return
        index = len(self._inputs[key])
        self._inputs[key].append(args[0].detach().reshape(-1, module.in_features))
        output.register_hook(partial(self._store_grad, key, index, module.out_features))

    def _store_grad(self, key: int, index: int, out_features: int, grad: torch.Tensor) -> None:
        self._grads[key][index] = grad.detach().reshape(-1, out_features)

    def factors(self, weight: nn.Parameter) -> tuple[torch.Tensor, torch.Tensor] | None:
        """``(U, V)`` of the layer whose weight is ``weight``, over the passes whose output got a
        gradient; None for a parameter that is no linear weight, or that got no gradient."""
        key = id(weight)
        if key not in self.layers or not self._grads[key]:
            return None
        passes = sorted(self._grads[key])
        return (torch.cat([self._grads[key][i] for i in passes]), torch.cat([self._inputs[key][i] for i in passes]))


def clip_coefficient(total_norm: torch.Tensor, max_norm: float) -> torch.Tensor:
    """The factor ``nn.utils.clip_grad_norm_`` multiplied the gradients by, from the total norm it
    returned (its own formula)."""
    return torch.clamp(max_norm / (total_norm + 1e-6), max=1.0)


def compress(parameters: Iterable[nn.Parameter], factors: LinearFactors, coefficient: torch.Tensor) -> CompactGradient:
    """The clipped gradients in ``parameters``' ``.grad`` as a :class:`CompactGradient`: a linear
    weight from its factors (U scaled by the clipping ``coefficient``) wherever they take fewer
    numbers than the weight, everything else dense."""
    layout: list[int] = []
    pieces: list[torch.Tensor] = []
    for param in parameters:
        if param.grad is None:
            layout.append(ABSENT)
            continue
        pair = factors.factors(param)
        if pair is not None and pair[0].shape[0] * sum(param.shape) < param.numel():
            outputs, inputs = pair
            layout.append(outputs.shape[0])
            pieces += [(outputs * coefficient).reshape(-1), inputs.reshape(-1)]
        else:
            layout.append(DENSE)
            pieces.append(param.grad.detach().reshape(-1))
    values = torch.cat(pieces).numpy() if pieces else np.zeros(0, np.float32)
    return CompactGradient(tuple(layout), values)


def expand(gradient: CompactGradient, parameters: Iterable[nn.Parameter], reuse: bool = False) -> list[torch.Tensor | None]:
    """The gradient of every parameter (None where :data:`ABSENT`), shaped as ``parameters``. A
    factored weight becomes ``U^T V``: one matrix product, run single-threaded by every process
    that calls this (the A3C learner and its actors set one torch thread), so equal bytes give
    equal gradients in every replica. ``reuse`` writes into the parameters' ``.grad`` tensors
    where they have the right shape: a fresh 8 MB tensor per update costs the kernel's page
    faults, as much again as the product."""
    parameters = list(parameters)
    sizes = [0 if code == ABSENT else param.numel() if code == DENSE else code * sum(param.shape)
             for param, code in zip(parameters, gradient.layout)]
    if len(gradient.layout) != len(parameters) or sum(sizes) != len(gradient.values):
        raise ValueError(f"a compact gradient of {len(gradient.layout)} parameters and {len(gradient.values)} values "
                         f"does not fit these {len(parameters)} parameters")
    values = torch.from_numpy(np.array(gradient.values))  # the object store's copy is read-only
    grads: list[torch.Tensor | None] = []
    offset = 0
    for param, code in zip(parameters, gradient.layout):
        if code == ABSENT:
            grads.append(None)
            continue
        target = param.grad if reuse and param.grad is not None and param.grad.shape == param.shape else None
        if code == DENSE:
            dense = values[offset:offset + param.numel()].view_as(param)
            grads.append(dense if target is None else target.copy_(dense))
            offset += param.numel()
        else:
            rows, (out_features, in_features) = code, param.shape
            outputs = values[offset:offset + rows * out_features].view(rows, out_features)
            offset += rows * out_features
            inputs = values[offset:offset + rows * in_features].view(rows, in_features)
            offset += rows * in_features
            grads.append(torch.mm(outputs.t(), inputs) if target is None else torch.mm(outputs.t(), inputs, out=target))
    return grads
