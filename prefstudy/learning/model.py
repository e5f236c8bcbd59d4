"""The preference-prediction networks: the paper's (Sec. IV-B) and two of ours.

A bidirectional LSTM embeds each trajectory of a query; a trajectory's tokens are its steps,
each the sum of embeddings of its action name and arguments (and, optionally, a linear
embedding of the symbolic state after the step). The query's choice is embedded by a lookup
table and concatenated with the two trajectory vectors; the L query vectors are concatenated
and an MLP with N heads predicts each sub-preference (``concat``, :class:`PreferenceNet`).
Two architectures beyond the paper share the encoder: ``set`` (:class:`SetPreferenceNet`,
order-invariant) and ``compositional`` (:class:`CompositionalPreferenceNet`, a posterior over
P from learned trajectory features and value embeddings).

Trajectories come from a finite pool, so a batch encodes each *distinct* trajectory once and
gathers (:meth:`PreferenceNet.forward`); gradients are exactly those of encoding every query
separately (:meth:`PreferenceNet.forward_naive`, kept for tests and the benchmark).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F
from torch.nn.utils.rnn import pack_padded_sequence

from ..planning.kitchen import ACTIONS, LOCATIONS, OBJECTS
from ..planning.preferences import value_index_table
from ..planning.trajectory import Trajectory

MAX_ARGS = 2  # Habitat skills take at most two arguments besides the robot
LENGTH_BUCKETS = 3  # the fused encoder's groups by length (2-4 measured alike, 1 slower)
ENTITIES = ("<none>", *dict.fromkeys((*LOCATIONS, *OBJECTS)))


@dataclass(frozen=True)
class PoolTensors:
    """The pool as padded token arrays.

    Attributes:
        actions: shape (T, S), action-name ids (0 = padding).
        args: shape (T, S, MAX_ARGS), entity ids (0 = none).
        states: shape (T, S, F), the true facts after each step (multi-hot), or None.
        lengths: shape (T,), steps per trajectory.
    """

    actions: torch.Tensor
    args: torch.Tensor
    states: torch.Tensor | None
    lengths: torch.Tensor


def pool_tensors(trajectories: tuple[Trajectory, ...], with_state: bool) -> PoolTensors:
    longest = max(len(t) for t in trajectories)
    actions = np.zeros((len(trajectories), longest), np.int64)
    args = np.zeros((len(trajectories), longest, MAX_ARGS), np.int64)
    facts = sorted({f for t in trajectories for s in t.steps for f in s.state}) if with_state else []
    fact_id = {f: i for i, f in enumerate(facts)}
    states = np.zeros((len(trajectories), longest, len(facts)), np.float32) if with_state else None
    for i, t in enumerate(trajectories):
        for j, step in enumerate(t.steps):
            actions[i, j] = ACTIONS.index(step.action[0]) + 1
            for k, a in enumerate(step.action[1][:-1][:MAX_ARGS]):
                args[i, j, k] = ENTITIES.index(a)
            if states is not None:
                states[i, j, [fact_id[f] for f in step.state]] = 1.0
    return PoolTensors(torch.from_numpy(actions), torch.from_numpy(args),
                       None if states is None else torch.from_numpy(states),
                       torch.tensor([len(t) for t in trajectories]))


@dataclass(frozen=True)
class ModelConfig:
    embedding: int
    hidden: int
    choice_embedding: int
    mlp: int
    with_state: bool
    features: int = 8


class TrajectoryEncoder(nn.Module):
    """BiLSTM over step tokens -> (2 * hidden,) per trajectory.

    :meth:`forward` runs each direction as one unidirectional LSTM over the padded batch, which
    takes oneDNN's fused RNN kernel on the CPU (packed input does not: it runs step by step).
    The backward direction reads each trajectory reversed within its own length, so padding
    comes after a trajectory's steps in both directions and never enters a state that is read;
    the final states are gathered at each trajectory's last step. That is the same function as
    the packed BiLSTM (:meth:`forward_packed`, kept as the reference for tests and the
    benchmark): a test checks outputs and gradients to 1e-5 in fp32. Both read the same
    ``nn.LSTM`` parameters, so checkpoints load into either.
    """

    def __init__(self, config: ModelConfig, n_facts: int) -> None:
        super().__init__()
        self.action = nn.Embedding(len(ACTIONS) + 1, config.embedding, padding_idx=0)
        self.entity = nn.Embedding(len(ENTITIES), config.embedding, padding_idx=0)
        self.state = nn.Linear(n_facts, config.embedding, bias=False) if config.with_state and n_facts else None
        self.lstm = nn.LSTM(config.embedding, config.hidden, batch_first=True, bidirectional=True)
        self.packed = False  # True: :meth:`forward` runs the packed reference (the benchmark's baseline)

    def tokens(self, pool: PoolTensors, ids: torch.Tensor, steps: int) -> torch.Tensor:
        """Step tokens of trajectories ``ids`` (shape (n,)), cut to ``steps`` -> shape (n, steps, E)."""
        tokens = self.action(pool.actions[ids, :steps]) + self.entity(pool.args[ids, :steps]).sum(dim=2)
        if self.state is not None and pool.states is not None:
            tokens = tokens + self.state(pool.states[ids, :steps])
        return tokens

    def _direction(self, tokens: torch.Tensor, suffix: str) -> torch.Tensor:
        """One direction of ``self.lstm`` (``suffix`` "" or "_reverse") run forward over
        ``tokens`` (shape (n, S, E)) -> every step's hidden state, shape (n, S, H)."""
        lstm = self.lstm
        params = [getattr(lstm, f"{name}_l0{suffix}") for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")]
        zeros = tokens.new_zeros(1, tokens.shape[0], lstm.hidden_size)
        # torch.lstm is what nn.LSTM.forward calls; called per direction to keep nn.LSTM's parameters
        return torch.lstm(tokens, (zeros, zeros), params, True, 1, 0.0, self.training, False, True)[0]

    def forward(self, pool: PoolTensors, ids: torch.Tensor) -> torch.Tensor:
        """Encode trajectories ``ids`` (shape (n,)) -> shape (n, 2 * hidden).

        The trajectories are sorted by length and run in :data:`LENGTH_BUCKETS` groups of equal
        count, each padded to its own longest: fewer padded steps (measured 1.2x over one group
        on the default pool, 1 thread), each trajectory still computed alone.
        """
        if self.packed:
            return self.forward_packed(pool, ids)
        order = torch.argsort(pool.lengths[ids], stable=True)
        parts = [self._fused(pool, ids[group]) for group in torch.tensor_split(order, LENGTH_BUCKETS) if len(group)]
        return torch.cat(parts)[torch.argsort(order)]

    def _fused(self, pool: PoolTensors, ids: torch.Tensor) -> torch.Tensor:
        """One group of :meth:`forward`, padded to its longest trajectory. Shapes (n,) -> (n, 2H)."""
        lengths = pool.lengths[ids]
        steps = int(lengths.max())  # the batch's longest, not the pool's: fewer padded steps
        tokens = self.tokens(pool, ids, steps)
        last = lengths - 1
        position = torch.arange(steps, device=ids.device)[None, :]
        # position t of the reversed copy reads step len - 1 - t; padding positions stay last
        reverse = torch.where(position < lengths[:, None], last[:, None] - position, position)  # (n, S)
        reversed_tokens = tokens.gather(1, reverse[:, :, None].expand_as(tokens))
        rows = torch.arange(len(ids), device=ids.device)
        forward = self._direction(tokens, "")[rows, last]
        backward = self._direction(reversed_tokens, "_reverse")[rows, last]
        return torch.cat([forward, backward], dim=1)

    def forward_packed(self, pool: PoolTensors, ids: torch.Tensor) -> torch.Tensor:
        """The same through ``pack_padded_sequence`` into the bidirectional ``nn.LSTM`` (the
        reference: exact by construction, slow on the CPU)."""
        tokens = self.tokens(pool, ids, pool.actions.shape[1])
        packed = pack_padded_sequence(tokens, pool.lengths[ids].cpu(), batch_first=True, enforce_sorted=False)
        _, (h, _) = self.lstm(packed)
        return torch.cat([h[0], h[1]], dim=1)


class PreferenceNet(nn.Module):
    """Query sequence -> one logit vector per sub-preference (the paper's architecture, ``concat``).

    Subclasses change only :meth:`_combine`, what is done with the encoded trajectories.
    """

    def __init__(self, config: ModelConfig, queries: int, head_sizes: tuple[int, ...], n_facts: int = 0) -> None:
        super().__init__()
        self.encoder = TrajectoryEncoder(config, n_facts)
        self.choice = nn.Embedding(3, config.choice_embedding)
        self._build(config, queries, head_sizes)

    def _build(self, config: ModelConfig, queries: int, head_sizes: tuple[int, ...]) -> None:
        width = queries * (4 * config.hidden + config.choice_embedding)
        self.trunk = nn.Sequential(nn.Linear(width, config.mlp), nn.ReLU(), nn.Linear(config.mlp, config.mlp), nn.ReLU())
        self.heads = nn.ModuleList(nn.Linear(config.mlp, k) for k in head_sizes)

    def _combine(self, encoded: torch.Tensor, choices: torch.Tensor) -> list[torch.Tensor]:
        # encoded: (B, L, 2, 2H) -> (B, L, 4H); with the choice: (B, L * (4H + C))
        b, length = choices.shape
        x = torch.cat([encoded.reshape(b, length, -1), self.choice(choices)], dim=2).reshape(b, -1)
        z = self.trunk(x)
        return [head(z) for head in self.heads]

    def forward(self, pool: PoolTensors, queries: torch.Tensor, choices: torch.Tensor) -> list[torch.Tensor]:
        """Logits of each head.

        Args:
            queries: shape (B, L, 2), trajectory ids. choices: shape (B, L).

        Returns:
            N tensors, tensor n of shape (B, |P^n|).
        """
        unique, inverse = torch.unique(queries, return_inverse=True)
        encoded = self.encoder(pool, unique)[inverse]  # (B, L, 2, 2H)
        return self._combine(encoded, choices)

    def forward_naive(self, pool: PoolTensors, queries: torch.Tensor, choices: torch.Tensor) -> list[torch.Tensor]:
        """The same, encoding every query trajectory separately (the slow reference)."""
        encoded = self.encoder(pool, queries.reshape(-1)).reshape(*queries.shape, -1)
        return self._combine(encoded, choices)

    def forward_shared(self, pool: PoolTensors, queries: torch.Tensor, choices: torch.Tensor) -> list[torch.Tensor]:
        """The same logits, computing the first trunk layer's trajectory block once per distinct
        query sequence of the batch (``concat`` only).

        The first layer is linear in [trajectory vectors, choice embeddings] of the L slots, so
        W x = W_traj · traj(S) + sum_l P_l[c_l]: the trajectory block depends on the sequence
        alone, and P_l = W_choice,l · E is a (3, mlp) table per slot. Examples of one sequence
        (every preference of the split answers it) then share the large block; the result
        equals :meth:`forward` up to floating-point summation order (a test checks loss and
        gradients to 1e-5). ``benchmarks/bench_training.py`` measures it; ``train_one`` uses it
        with ``training.sampling: sequences``, whose batches are whole sequences.
        """
        b, length = choices.shape
        sequences, sequence_of = torch.unique(queries.reshape(b, -1), dim=0, return_inverse=True)
        sequences = sequences.reshape(-1, length, 2)
        unique, inverse = torch.unique(sequences, return_inverse=True)
        encoded = self.encoder(pool, unique)[inverse].reshape(len(sequences), length, -1)  # (S, L, 4H)
        first = self.trunk[0]
        width = encoded.shape[2]
        weight = first.weight.reshape(first.out_features, length, -1)  # (mlp, L, 4H + C)
        # one (S, L * 4H) x (L * 4H, mlp) matmul; an einsum over the strided slice ran as a bmm with copies
        trajectory_block = encoded.reshape(len(sequences), -1) @ weight[:, :, :width].reshape(first.out_features, -1).T  # (S, mlp)
        table = torch.einsum("mlc,kc->lkm", weight[:, :, width:], self.choice.weight)  # (L, 3, mlp)
        choice_block = table[torch.arange(length, device=choices.device)[None, :], choices].sum(dim=1)  # (B, mlp)
        z = self.trunk[1:](trajectory_block[sequence_of] + choice_block + first.bias)
        return [head(z) for head in self.heads]

    def forward_slots(self, pool: PoolTensors, queries: torch.Tensor, choices: torch.Tensor) -> list[torch.Tensor]:
        """The same logits, computing the first trunk layer once per (query slot, side, distinct
        trajectory of the batch) and once per (slot, choice), then summing per example (``concat``
        only; per-example batches).

        The first layer is linear in the 2L trajectory vectors and the L choice embeddings, so
        W x = sum_{l,s} W_{l,s} g(q_{l,s}) + sum_l W_{l,c} E[c_l]: with U distinct trajectories in
        the batch, a (U, 2H) x (2H, 2L * mlp) matmul gives every trajectory's block in every slot,
        and an ``embedding_bag`` sums each example's 3L rows. That costs U / B of the per-example
        matmul, so it pays when the batch has more examples than distinct trajectories (measured:
        1.58x at batch 1024 and 3.6x at 4096 on the default pool, slower at 256 and 512). Equal to :meth:`forward` up to
        floating-point summation order (a test checks logits and gradients to 1e-5).
        """
        b, length = choices.shape
        unique, inverse = torch.unique(queries, return_inverse=True)  # inverse: (B, L, 2)
        encoded = self.encoder(pool, unique)  # (U, 2H)
        first = self.trunk[0]
        side = encoded.shape[1]
        weight = first.weight.reshape(first.out_features, length, -1)  # (mlp, L, 4H + C)
        trajectory_weight = weight[:, :, : 2 * side].reshape(first.out_features, 2 * length, side)  # (mlp, 2L, 2H)
        # row u * 2L + (2l + s): trajectory u's block in slot l, side s
        blocks = (encoded @ trajectory_weight.permute(2, 1, 0).reshape(side, -1)).reshape(-1, first.out_features)  # (U * 2L, mlp)
        choice_table = torch.einsum("mlc,kc->lkm", weight[:, :, 2 * side :], self.choice.weight).reshape(-1, first.out_features)  # (3L, mlp)
        slots = torch.arange(2 * length, device=queries.device)
        trajectory_rows = inverse.reshape(b, -1) * (2 * length) + slots[None, :]  # (B, 2L)
        choice_rows = len(blocks) + 3 * torch.arange(length, device=choices.device)[None, :] + choices  # (B, L)
        rows = torch.cat([trajectory_rows, choice_rows], dim=1)
        summed = F.embedding_bag(rows, torch.cat([blocks, choice_table]), mode="sum")  # (B, mlp)
        z = self.trunk[1:](summed + first.bias)
        return [head(z) for head in self.heads]


class SetPreferenceNet(PreferenceNet):
    """Order-invariant (``set``): one per-query network shared by the L slots, mean-pooled over
    the queries, then the trunk and the heads — the paper's wish to predict "irrespective of
    the specific queries posed to the user or their order"."""

    def _build(self, config: ModelConfig, queries: int, head_sizes: tuple[int, ...]) -> None:
        width = 4 * config.hidden + config.choice_embedding
        self.per_query = nn.Sequential(nn.Linear(width, config.mlp), nn.ReLU(), nn.Linear(config.mlp, config.mlp), nn.ReLU())
        self.trunk = nn.Sequential(nn.Linear(config.mlp, config.mlp), nn.ReLU())
        self.heads = nn.ModuleList(nn.Linear(config.mlp, k) for k in head_sizes)

    def _combine(self, encoded: torch.Tensor, choices: torch.Tensor) -> list[torch.Tensor]:
        b, length = choices.shape
        x = torch.cat([encoded.reshape(b, length, -1), self.choice(choices)], dim=2)  # (B, L, 4H + C)
        z = self.trunk(self.per_query(x).mean(dim=1))
        return [head(z) for head in self.heads]


def choice_log_probabilities(diff: torch.Tensor, beta: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """log P(answer | diff) of the three-outcome choice model of :mod:`prefstudy.data.users`, stably.

    P(a) = sigmoid(beta (diff - tau)), P(b) = sigmoid(beta (-diff - tau)), and
    P(none) = sigmoid(beta (tau - diff)) sigmoid(beta (diff + tau)) (1 - exp(-2 beta tau)),
    which is 1 - P(a) - P(b) written without cancellation.

    Args:
        diff: any shape (...), cost(b) - cost(a).
        beta, tau: scalars, > 0.

    Returns:
        Shape (..., 3): the answers a, b and no preference.
    """
    log_a = F.logsigmoid(beta * (diff - tau))
    log_b = F.logsigmoid(beta * (-diff - tau))
    log_none = F.logsigmoid(beta * (tau - diff)) + F.logsigmoid(beta * (diff + tau)) + torch.log(-torch.expm1(-2 * beta * tau))
    return torch.stack([log_a, log_b, log_none], dim=-1)


def choice_log_likelihood(diff: torch.Tensor, choices: torch.Tensor, beta: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """log P(S | p) under :func:`choice_log_probabilities`.

    Args:
        diff: shape (B, L, P), cost(b) - cost(a) under each preference.
        choices: shape (B, L), codes 0 (a), 1 (b), 2 (no preference).
        beta, tau: scalars, > 0.

    Returns:
        Shape (B, P): log P(S | p), summed over the L queries.
    """
    per_choice = choice_log_probabilities(diff, beta, tau)  # (B, L, P, 3)
    index = choices[:, :, None, None].expand(*diff.shape, 1)
    return per_choice.gather(3, index)[..., 0].sum(dim=1)


def head_log_marginals(log_posterior: torch.Tensor, value_indices: torch.Tensor, head_sizes: tuple[int, ...]) -> list[torch.Tensor]:
    """Per-head log-marginals of a posterior over P. Shapes (B, P), (P, N) -> N of (B, |P^n|)."""
    out = []
    for n, k in enumerate(head_sizes):
        member = value_indices[:, n][None, :] == torch.arange(k, device=log_posterior.device)[:, None]  # (k, P)
        masked = log_posterior[:, None, :].masked_fill(~member[None], float("-inf"))
        out.append(torch.logsumexp(masked, dim=2))
    return out


class CompositionalPreferenceNet(PreferenceNet):
    """``compositional``: a posterior over all of P from learned trajectory features.

    The BiLSTM gives each trajectory a feature vector g(xi) in R^d; each sub-preference value
    has an embedding e[n, v] in R^d, and preference p weighs features by
    w(p) = sum_n e[n, v_n(p)] (additive, as the paper's cost model). The three-outcome choice
    model on w(p) . (g(b) - g(a)), with a learned beta > 0 and margin tau >= 0, gives
    log P(S | p) for every p; with a uniform prior the posterior is its softmax over P, and each
    head outputs that posterior's log-marginal (the logits). It sees only the trajectories'
    tokens and the choices, never the true features or costs — but it assumes the simulator's
    form: additive utilities and this choice model.
    """

    def _build(self, config: ModelConfig, queries: int, head_sizes: tuple[int, ...]) -> None:
        self.head_sizes = head_sizes
        self.feature = nn.Linear(2 * config.hidden, config.features)
        self.values = nn.ModuleList(nn.Embedding(k, config.features) for k in head_sizes)
        self.register_buffer("value_indices", torch.from_numpy(value_index_table(head_sizes)), persistent=False)
        # softplus^-1: beta starts at 1, tau at 0.1
        self.raw_beta = nn.Parameter(torch.tensor(math.log(math.e - 1.0)))
        self.raw_tau = nn.Parameter(torch.tensor(math.log(math.expm1(0.1))))

    @property
    def beta(self) -> torch.Tensor:
        return F.softplus(self.raw_beta)

    @property
    def tau(self) -> torch.Tensor:
        return F.softplus(self.raw_tau) + 1e-6  # > 0: "no preference" keeps a finite likelihood

    def preference_weights(self) -> torch.Tensor:
        """Shape (P, d): w(p) = sum_n e[n, v_n(p)]."""
        return sum(emb(self.value_indices[:, n]) for n, emb in enumerate(self.values))

    def log_posterior(self, features: torch.Tensor, choices: torch.Tensor) -> torch.Tensor:
        """log P(p | S). Shapes (B, L, 2, d) trajectory features, (B, L) -> (B, P)."""
        diff = (features[:, :, 1] - features[:, :, 0]) @ self.preference_weights().T  # (B, L, P)
        return torch.log_softmax(choice_log_likelihood(diff, choices, self.beta, self.tau), dim=1)

    def posterior(self, pool: PoolTensors, queries: torch.Tensor, choices: torch.Tensor) -> torch.Tensor:
        """P(p | S) over all of P. Shapes (B, L, 2), (B, L) -> (B, P)."""
        unique, inverse = torch.unique(queries, return_inverse=True)
        return self.log_posterior(self.feature(self.encoder(pool, unique)[inverse]), choices).exp()

    def answer_probabilities(self, pool: PoolTensors, pairs: torch.Tensor) -> torch.Tensor:
        """P(answer | pair, p) under the learned features and choice model: the likelihood one
        answered query contributes to :meth:`posterior` (whose prior is uniform), so the posterior
        after any number of queries is the normalised product of these. Shapes (Q, 2) ->
        (Q, |P|, 3), the answers a (the pair's first), b and no preference."""
        unique, inverse = torch.unique(pairs, return_inverse=True)
        features = self.feature(self.encoder(pool, unique))[inverse]  # (Q, 2, d)
        diff = (features[:, 1] - features[:, 0]) @ self.preference_weights().T  # (Q, P)
        return choice_log_probabilities(diff, self.beta, self.tau).exp()

    def _combine_features(self, features: torch.Tensor, choices: torch.Tensor) -> list[torch.Tensor]:
        """Per-head log-marginals from trajectory features of shape (B, L, 2, d)."""
        return head_log_marginals(self.log_posterior(features, choices), self.value_indices, self.head_sizes)

    def _combine(self, encoded: torch.Tensor, choices: torch.Tensor) -> list[torch.Tensor]:
        return self._combine_features(self.feature(encoded), choices)


ARCHITECTURES: dict[str, type[PreferenceNet]] = {
    "concat": PreferenceNet, "set": SetPreferenceNet, "compositional": CompositionalPreferenceNet,
}


class UncertaintyWeights(nn.Module):
    """Learned multi-task weights (Kendall, Gal & Cipolla 2018, homoscedastic uncertainty):
    loss = sum_n exp(-s_n) * l_n + s_n, with learned log-variances s_n; the ``+ s_n`` term is the
    regulariser that keeps the weights alpha_n = exp(-s_n) from collapsing to zero."""

    def __init__(self, heads: int) -> None:
        super().__init__()
        self.log_variance = nn.Parameter(torch.zeros(heads))

    def forward(self, losses: torch.Tensor) -> torch.Tensor:
        return (torch.exp(-self.log_variance) * losses + self.log_variance).sum()

    @property
    def alphas(self) -> np.ndarray:
        return torch.exp(-self.log_variance).detach().numpy()


def head_losses(logits: list[torch.Tensor], targets: list[torch.Tensor]) -> torch.Tensor:
    """Per-head mean KL divergence from the target distribution to the softmax.

    For one-hot targets (single-target supervision) this is the cross-entropy of eq. (4); for
    PMF targets it is eq. (5), which equals the cross-entropy minus the target's entropy.

    Returns:
        Tensor of shape (N,).
    """
    out = []
    for z, p in zip(logits, targets):
        log_q = torch.log_softmax(z, dim=1)
        entropy_term = torch.where(p > 0, p * torch.log(p.clamp_min(1e-12)), torch.zeros_like(p))
        out.append((entropy_term - p * log_q).sum(dim=1).mean())
    return torch.stack(out)
