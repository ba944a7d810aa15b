"""Small network builders shared by every algorithm."""

from __future__ import annotations

import contextlib
import contextvars
import weakref
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import torch
from torch import nn

from mtirl.api import SuiteSpec

THIN_INPUTS = 16
"""A first layer with fewer inputs than this is a :class:`ThinInputLinear` (unless turned off)."""

_THIN_INPUT_GRAD: contextvars.ContextVar[bool] = contextvars.ContextVar("thin_input_grad",
                                                                        default=True)


@contextlib.contextmanager
def layer_options(*, thin_input_grad: bool) -> Iterator[None]:
    """Networks that :func:`mlp` builds inside the block take thin first layers as
    :class:`ThinInputLinear` (true, the default outside any block) or as plain
    :class:`torch.nn.Linear` (false: the gradients of versions before it, bit for bit)."""
    token = _THIN_INPUT_GRAD.set(thin_input_grad)
    try:
        yield
    finally:
        _THIN_INPUT_GRAD.reset(token)


class _ContiguousGrad(torch.autograd.Function):
    """The identity whose backward hands on a contiguous gradient (a parameter's gradient in the
    parameter's own layout, as code that flattens gradients with ``view`` expects). Its backward
    is made of differentiable operations, so second-order gradients pass through it."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor) -> torch.Tensor:
        return x.view_as(x)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> torch.Tensor:
        return grad.contiguous()


class ThinInputLinear(nn.Linear):
    """``nn.Linear`` for a layer with few inputs: y = x W^T + b, the same function and
    parameters, its weight's gradient dL/dW = (x^T dL/dy)^T computed in that order.

    ``F.linear`` hands autograd W^T as a transposed view, and autograd then computes the weight's
    gradient in W's own layout, dL/dW = (dL/dy)^T x: a [out, B] x [B, in] product whose result
    has `in` (8-15) columns, which the BLAS kernels run at a fraction of their speed (2.36 ms at
    B = 6,400 in reacher2's profile, against 0.38 ms for x^T dL/dy). Giving the product a
    contiguous copy of W^T (out x in numbers, copied once per forward) makes autograd take
    x^T dL/dy, an [in, B] x [B, out] product (its transpose handed on as a contiguous
    gradient, in W's layout). The sum over the batch runs in another order, so
    the weight's gradient (and, through the copy's layout, the input's) differ in their last
    bits from ``nn.Linear``'s; see README, "Determinism"."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        weight_t = _ContiguousGrad.apply(self.weight).t().contiguous()
        if x.dim() == 2:
            # the product itself, not a view of it: the in-place activation after it would
            # otherwise make autograd copy the view's gradient into a zeroed buffer
            return torch.addmm(self.bias, x, weight_t)
        out = torch.addmm(self.bias, x.reshape(-1, x.shape[-1]), weight_t)
        return out.reshape(*x.shape[:-1], weight_t.shape[1])


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, *, slope: float = 0.01,
        unique_rows: bool = False) -> nn.Sequential:
    """in -> hidden... -> out with leaky-ReLU between layers (the S-GAIL code's choice).

    The activations run in place on their linear layer's output (which no backward needs):
    one tensor fewer per layer, and the same results bit for bit, since the backward reads the
    sign of the output, which for a positive slope is the input's.

    `unique_rows` (for suites with ``SuiteSpec.finite_states``) gives a :class:`UniqueRowsMLP`:
    the same layers and parameters, evaluated once per distinct input row. A first layer with
    fewer than :data:`THIN_INPUTS` inputs is a :class:`ThinInputLinear` (the same parameters
    and state-dict keys) unless built inside ``layer_options(thin_input_grad=False)``."""
    dims = [in_dim, *hidden, out_dim]
    thin = _THIN_INPUT_GRAD.get() and in_dim < THIN_INPUTS
    layers: list[nn.Module] = [(ThinInputLinear if thin else nn.Linear)(dims[0], dims[1])]
    for i, o in zip(dims[1:-1], dims[2:], strict=True):
        layers += [nn.LeakyReLU(slope, inplace=True), nn.Linear(i, o)]
    return UniqueRowsMLP(*layers) if unique_rows else nn.Sequential(*layers)


class UniqueRowsMLP(nn.Sequential):
    """An MLP that evaluates each distinct row of its input once and copies the results out.

    On a grid a batch of thousands of steps holds a few hundred distinct (s, c) inputs; every
    network pass of an update (TRPO's Fisher-vector products and line search, the
    discriminator's and the value function's steps) then costs a few hundred rows. The function
    is the same, y_i = net(x_i) for every row, and so are the gradients,
    dL/dtheta = sum_i dL/dy_i dy_i/dtheta = sum_u (sum_{i: x_i = u} dL/dy_i) dy_u/dtheta, up to
    floating-point summation order (the inner sums are taken before the network's backward
    pass instead of inside its matrix products): the last bits of results differ from the plain
    :class:`torch.nn.Sequential`'s, and with them the path of a long training.

    Rows are grouped by a fixed random projection of each row (one matrix-vector product and a
    sort of the keys), and the grouping is checked exactly (every row equal to its group's
    first); where the check fails, where fewer than half the rows repeat, where there are
    fewer than :data:`MIN_ROWS` rows (acting on a few hundred slots gains little), or where the
    input needs its own gradient (an input-gradient penalty), the plain pass runs. State-dict
    keys are those of the plain MLP, so checkpoints load either way.

    A caller that evaluates many subsets of one fixed input (minibatches of a regression) groups
    it once with :func:`unique_row_groups` and runs :meth:`plain` on the distinct rows; one that
    evaluates the network on the same batch many times (the discriminator's steps, TRPO's
    surrogate and line search) calls it through :func:`forward_from`, which builds and groups
    the input once per batch.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        groups = None if x.requires_grad or x.dim() < 2 else unique_row_groups(x)
        if groups is None:
            return super().forward(x)
        first, inverse = groups
        flat = x.reshape(-1, x.shape[-1])
        out = super().forward(flat.index_select(0, first)).index_select(0, inverse)
        return out.reshape(*x.shape[:-1], out.shape[-1])

    def plain(self, x: torch.Tensor) -> torch.Tensor:
        """The layers on every row of `x`, without grouping."""
        return super().forward(x)


def forward_from(net: nn.Module, build: Callable[..., torch.Tensor], *sources: torch.Tensor
                 ) -> torch.Tensor:
    """``net(build(*sources))``, where `build` makes the network's input rows from the batch's
    tensors (`sources`: observations, actions, contexts).

    For a :class:`UniqueRowsMLP` the built input's distinct rows and the map back to every row
    are remembered for as long as these very source tensors live unmodified (the same objects,
    the same version counters), so a network evaluated again on the same batch neither builds
    its input nor groups it again: the result is the one ``net(build(*sources))`` gives, to
    the bit. `build` must be a function or bound method (its identity is part of the key) and a
    pure function of the sources. Any other network, sources that require gradients and
    inference-mode tensors (they keep no version counter) take the plain call.
    """
    if not isinstance(net, UniqueRowsMLP) or any(s.requires_grad or s.is_inference() for s in sources):
        return net(build(*sources))
    # the key holds no object strongly (a bound method's instance and the network are
    # checked through weak references), so remembering keeps nothing alive
    owner = getattr(build, "__self__", None)
    key = (id(net), getattr(build, "__func__", build), id(owner), *map(id, sources))
    entry = _MEMO.get(key)
    if entry is not None and not entry.matches(net, owner, sources):
        entry = None
    if entry is None:
        x = build(*sources)
        if x.requires_grad or x.dim() < 2:
            return net(x)
        try:
            entry = _RowsMemo(net, owner, sources, x, key)
        except TypeError:  # an owner without weak references: nothing is remembered
            return net(x)
    if entry.groups is None:
        return net.plain(build(*sources))
    out = net.plain(entry.distinct).index_select(0, entry.groups[1])
    return out.reshape(*entry.lead, out.shape[-1])


class _RowsMemo:
    """One remembered grouping of :func:`forward_from`; dropped when a source tensor dies."""

    __slots__ = ("net", "owner", "refs", "versions", "groups", "distinct", "lead", "__weakref__")

    def __init__(self, net: nn.Module, owner: object | None, sources: Sequence[torch.Tensor],
                 x: torch.Tensor, key: tuple) -> None:
        me = weakref.ref(self)

        def drop(_ref: weakref.ref) -> None:
            entry = me()
            if entry is not None and _MEMO.get(key) is entry:
                del _MEMO[key]

        self.net = weakref.ref(net, drop)
        self.owner = _no_owner if owner is None else weakref.ref(owner, drop)
        self.refs = tuple(weakref.ref(s, drop) for s in sources)
        self.versions = tuple(s._version for s in sources)
        self.groups = unique_row_groups(x)
        flat = x.reshape(-1, x.shape[-1])
        self.distinct = None if self.groups is None else flat.index_select(0, self.groups[0])
        self.lead = x.shape[:-1]
        while len(_MEMO) >= _MEMO_SIZE:
            del _MEMO[next(iter(_MEMO))]
        _MEMO[key] = self

    def matches(self, net: nn.Module, owner: object | None, sources: Sequence[torch.Tensor]) -> bool:
        return (self.net() is net and self.owner() is owner
                and all(r() is s for r, s in zip(self.refs, sources))
                and self.versions == tuple(s._version for s in sources))


def _no_owner() -> None:
    """The owner of a plain function `build` (stands in for a weak reference)."""


_MEMO: dict[tuple, _RowsMemo] = {}
_MEMO_SIZE = 64
"""Most groupings :func:`forward_from` remembers (the oldest goes first)."""


MIN_ROWS = 512
"""Fewest rows :class:`UniqueRowsMLP` groups."""


_PROJECTIONS: dict[int, torch.Tensor] = {}


def unique_row_groups(x: torch.Tensor, min_rows: int = MIN_ROWS
                      ) -> tuple[torch.Tensor, torch.Tensor] | None:
    """(first, inverse) for the rows of `x` [..., d] flattened to [n, d]: ``first`` [u] indexes
    one row of each distinct value, ``x[first][inverse] == x`` exactly; None when fewer than
    half the rows repeat or there are fewer than `min_rows`."""
    d = x.shape[-1]
    flat = x.reshape(-1, d)
    n = flat.shape[0]
    if n < max(min_rows, 2) or not flat.dtype.is_floating_point:
        return None
    proj = _PROJECTIONS.get(d)
    if proj is None or proj.dtype != flat.dtype:
        # a private generator: the global torch stream is not touched
        gen = torch.Generator().manual_seed(0x5EED + d)
        proj = _PROJECTIONS[d] = (torch.rand(d, generator=gen, dtype=torch.float64) + 0.5).to(flat.dtype)
    keys, inverse = torch.unique(flat @ proj, sorted=True, return_inverse=True)
    if 2 * keys.shape[0] > n:
        return None
    first = torch.empty(keys.shape[0], dtype=torch.long).scatter_(0, inverse, torch.arange(n))
    if not torch.equal(flat.index_select(0, first).index_select(0, inverse), flat):
        return None  # two distinct rows share a key: no grouping, the plain pass
    return first, inverse


def state_features(obs: torch.Tensor, absorbing: torch.Tensor) -> torch.Tensor:
    """[..., d] observations and [...] absorbing flags -> [..., d + 1] network inputs.

    The absorbing state is the zero observation with the extra flag set, so a reward or value
    network can tell it apart from every real state.
    """
    flag = absorbing.to(obs.dtype).unsqueeze(-1)
    return torch.cat([obs * (1.0 - flag), flag], dim=-1)


def encode_actions(spec: SuiteSpec, actions: torch.Tensor, absorbing: torch.Tensor) -> torch.Tensor:
    """Actions as network inputs: one-hot for discrete spaces, raw for continuous; zero in the
    absorbing state, where the action is meaningless."""
    if spec.discrete:
        enc = nn.functional.one_hot(actions, spec.action_dim).to(torch.float32)
    else:
        enc = actions.reshape(*actions.shape[: absorbing.dim()], -1).to(torch.float32)
    return enc * (~absorbing).to(torch.float32).unsqueeze(-1)
