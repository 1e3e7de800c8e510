"""The cognitive network of `models/src/net/` as a PyTorch module, to time other runtimes on it.

A replica for measurement only: burn stays the definition. It loads burn's
`model.safetensors` (linear weights stored `[in, out]`, as burn keeps them) and reads burn's
padded batch tensors (`models/src/net/input.rs`, `Batch`). One class per block of
`models/src/net/`, in the same order, with the same equations:

- `AgentAttention` (`attention.rs`): burn's multi-head attention with padded keys filled
  with -1e4 before the softmax, then `h = x + GLU(a)`, `y = LayerNorm(h + MLP(h))`.
- `Lstm` (`lstm.rs`): gates i, f, g, o; the input projection of all steps in one product.
- `Safety`, `Behaviour`, `Priority` (`safety.rs`, `behaviour.rs`, `priority.rs`).
- `Leanformer` (`leanformer.rs`): the target's token queries every agent's.
- `Decoder` (`decoder.rs`): nine modes over 25 steps of 0.2 s, GroupNorm, MLP, heads.

Shapes: `B` targets, `A` agent slots per window (padded), `T = 16` history steps.
"""

import torch
from torch import nn
from torch.nn import functional as F
from safetensors.torch import load_file

HISTORY = 16
FUTURE = 25
STEP_SECONDS = 0.2
LATERAL = LONGITUDINAL = 3
MODES = LATERAL * LONGITUDINAL
# burn's `MultiHeadAttentionConfig::min_float`, the score of a padded key.
MIN_FLOAT = -1.0e4
# burn's LayerNorm and GroupNorm epsilon.
EPSILON = 1e-5


class Linear(nn.Module):
    """`x W + b` with burn's `[in, out]` weight."""

    def __init__(self, weights, name, bias=True):
        super().__init__()
        self.weight = nn.Parameter(weights[f"{name}.weight"], requires_grad=False)
        self.bias = nn.Parameter(weights[f"{name}.bias"], requires_grad=False) if bias else None

    def forward(self, x):
        y = x @ self.weight
        return y + self.bias if self.bias is not None else y


class LayerNorm(nn.Module):
    """burn's LayerNorm: biased variance, epsilon 1e-5, `gamma` and `beta`."""

    def __init__(self, weights, name):
        super().__init__()
        self.gamma = nn.Parameter(weights[f"{name}.gamma"], requires_grad=False)
        self.beta = nn.Parameter(weights[f"{name}.beta"], requires_grad=False)

    def forward(self, x):
        return F.layer_norm(x, x.shape[-1:], self.gamma, self.beta, EPSILON)


class Mha(nn.Module):
    """burn's `MultiHeadAttention`: `softmax(q k^T / sqrt(d_k))` per head, padded keys -1e4."""

    def __init__(self, weights, name, heads):
        super().__init__()
        self.query, self.key = Linear(weights, f"{name}.query"), Linear(weights, f"{name}.key")
        self.value, self.output = Linear(weights, f"{name}.value"), Linear(weights, f"{name}.output")
        self.heads = heads

    def forward(self, query, key, padding):
        """`query [B, Q, d]`, `key [B, A, d]` (also the values), `padding [B, A]` (1: no agent)."""
        b, nq, d = query.shape
        dk = d // self.heads

        def split(x):
            return x.reshape(b, x.shape[1], self.heads, dk).transpose(1, 2)

        q, k, v = split(self.query(query)), split(self.key(key)), split(self.value(key))
        scores = q @ k.transpose(2, 3) / (dk**0.5)
        scores = scores.masked_fill(padding[:, None, None, :] > 0.5, MIN_FLOAT)
        context = torch.softmax(scores, dim=3) @ v
        return self.output(context.transpose(1, 2).reshape(b, nq, d))


class AgentAttention(nn.Module):
    """The encoders' shared tail (`attention.rs`)."""

    def __init__(self, weights, name, heads):
        super().__init__()
        self.attention = Mha(weights, f"{name}.attention", heads)
        self.gate = Linear(weights, f"{name}.gate")
        self.mlp_in, self.mlp_out = Linear(weights, f"{name}.mlp_in"), Linear(weights, f"{name}.mlp_out")
        self.norm = LayerNorm(weights, f"{name}.norm")

    def forward(self, x, padding):
        a = self.attention(x, x, padding)
        value, gate = self.gate(a).chunk(2, dim=-1)
        h = x + value * torch.sigmoid(gate)
        return self.norm(h + self.mlp_out(torch.relu(self.mlp_in(h))))


class Lstm(nn.Module):
    """`lstm.rs`: `[i, f, g, o] = x W_x + b + h W_h`, from a zero state."""

    def __init__(self, weights, name):
        super().__init__()
        self.input = Linear(weights, f"{name}.input")
        self.recurrent = Linear(weights, f"{name}.recurrent", bias=False)
        self.hidden = self.recurrent.weight.shape[0]

    def run(self, projected, steps=None, all_steps=False):
        """`projected [N, T, 4h]`, or `[N, 4h]` the same at each of `steps` steps."""
        constant = projected.dim() == 2
        steps = steps if constant else projected.shape[1]
        n = projected.shape[0]
        h = c = projected.new_zeros(n, self.hidden)
        out = []
        for t in range(steps):
            x = projected if constant else projected[:, t]
            gates = x if t == 0 else x + self.recurrent(h)
            i, f, g, o = gates.chunk(4, dim=1)
            c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
            h = torch.sigmoid(o) * torch.tanh(c)
            if all_steps:
                out.append(h)
        return torch.stack(out, dim=1) if all_steps else h

    def last(self, x):
        """The last hidden state over `x [N, T, d_input]`: `[N, h]`."""
        return self.run(self.input(x))


class Safety(nn.Module):
    """`safety.rs`: `H = relu(Â relu(q W_q) W_g)`, then the tail."""

    def __init__(self, weights, name, heads):
        super().__init__()
        self.node, self.graph = Linear(weights, f"{name}.node"), Linear(weights, f"{name}.graph")
        self.tail = AgentAttention(weights, f"{name}.tail", heads)

    def forward(self, safety, adjacency, padding):
        x = torch.relu(self.node(safety))
        return self.tail(torch.relu(self.graph(adjacency @ x)), padding)


class Behaviour(nn.Module):
    """`behaviour.rs`: `relu([LSTM(b), q] W_j)`, then the tail."""

    def __init__(self, weights, name, heads):
        super().__init__()
        self.lstm = Lstm(weights, f"{name}.lstm")
        self.join = Linear(weights, f"{name}.join")
        self.tail = AgentAttention(weights, f"{name}.tail", heads)

    def forward(self, behaviour, q, padding):
        b, a, _ = q.shape
        e = self.lstm.last(behaviour).reshape(b, a, -1)
        return self.tail(torch.relu(self.join(torch.cat([e, q], dim=2))), padding)


class Priority(nn.Module):
    """`priority.rs`: `relu(LSTM([S, P]) W_e)`, then the tail."""

    def __init__(self, weights, name, heads):
        super().__init__()
        self.lstm = Lstm(weights, f"{name}.lstm")
        self.embed = Linear(weights, f"{name}.embed")
        self.tail = AgentAttention(weights, f"{name}.tail", heads)

    def forward(self, priority, padding):
        b, a = padding.shape
        e = self.lstm.last(priority).reshape(b, a, -1)
        return self.tail(torch.relu(self.embed(e)), padding)


class Leanformer(nn.Module):
    """`leanformer.rs`: `u = LN(z_0 + MHA(z_0, Z, Z))`, `c = LN(u + FFN(u))`."""

    def __init__(self, weights, name, heads):
        super().__init__()
        self.fuse = Linear(weights, f"{name}.fuse")
        self.attention = Mha(weights, f"{name}.attention", heads)
        self.norm_attention = LayerNorm(weights, f"{name}.norm_attention")
        self.ffn_in, self.ffn_out = Linear(weights, f"{name}.ffn_in"), Linear(weights, f"{name}.ffn_out")
        self.norm_ffn = LayerNorm(weights, f"{name}.norm_ffn")

    def forward(self, streams, padding):
        tokens = self.fuse(torch.cat(streams, dim=2))
        target = tokens[:, :1]
        u = self.norm_attention(target + self.attention(target, tokens, padding))
        c = self.norm_ffn(u + self.ffn_out(torch.relu(self.ffn_in(u))))
        return c[:, 0]


class Decoder(nn.Module):
    """`decoder.rs`: nine maneuver modes, each a 25-step LSTM of one projected input."""

    def __init__(self, weights, name, groups):
        super().__init__()
        self.lateral = Linear(weights, f"{name}.lateral")
        self.longitudinal = Linear(weights, f"{name}.longitudinal")
        self.lstm = Lstm(weights, f"{name}.lstm")
        self.gamma = nn.Parameter(weights[f"{name}.norm.gamma"], requires_grad=False)
        self.beta = nn.Parameter(weights[f"{name}.norm.beta"], requires_grad=False)
        self.groups = groups
        self.mlp_in, self.mlp_out = Linear(weights, f"{name}.mlp_in"), Linear(weights, f"{name}.mlp_out")
        maneuvers = torch.zeros(MODES, LATERAL + LONGITUDINAL)
        for m in range(MODES):
            maneuvers[m, m // LONGITUDINAL] = 1.0
            maneuvers[m, LATERAL + m % LONGITUDINAL] = 1.0
        self.register_buffer("maneuvers", maneuvers)
        self.register_buffer("times", torch.arange(1, FUTURE + 1, dtype=torch.float32) * STEP_SECONDS)

    def forward(self, context, velocity):
        b, d = context.shape
        x = torch.cat([context[:, None].expand(b, MODES, d), self.maneuvers[None].expand(b, MODES, -1)], dim=2)
        hidden = self.lstm.run(self.lstm.input(x.reshape(b * MODES, -1)), FUTURE, all_steps=True)
        normed = F.group_norm(hidden.reshape(b * MODES * FUTURE, -1), self.groups, self.gamma, self.beta, EPSILON)
        r = self.mlp_out(torch.relu(self.mlp_in(normed))).reshape(b, MODES, FUTURE, 5)
        times = self.times.reshape(1, 1, FUTURE, 1)
        mu = velocity.reshape(b, 1, 1, 2) * times + r[..., 0:2] * times
        sigma = torch.exp(r[..., 2:4].clamp(-6.0, 4.0)) * (times + STEP_SECONDS)
        rho = 0.95 * torch.tanh(r[..., 4])
        lat = F.log_softmax(self.lateral(context), dim=1)
        lon = F.log_softmax(self.longitudinal(context), dim=1)
        log_p = (lat[:, :, None] + lon[:, None, :]).reshape(b, MODES)
        return mu, sigma, rho, log_p


class Cognitive(nn.Module):
    """`net/mod.rs`: the full model (ablation F) as `model.json` describes it."""

    def __init__(self, weights_path, heads=4, groups=4):
        super().__init__()
        w = load_file(weights_path)
        self.safety = Safety(w, "Cognitive.safety", heads)
        self.behaviour = Behaviour(w, "Cognitive.behaviour", heads)
        self.priority = Priority(w, "Cognitive.priority", heads)
        self.interaction = Leanformer(w, "Cognitive.interaction", heads)
        self.decoder = Decoder(w, "Cognitive.decoder", groups)

    def forward(self, safety, behaviour, priority, adjacency, padding, velocity):
        """burn's `Batch` tensors (padding as 0/1) -> `mu`, `sigma`, `rho`, `log_p`."""
        q = self.safety(safety, adjacency, padding)
        streams = [self.behaviour(behaviour, q, padding), q, self.priority(priority, padding)]
        return self.decoder(self.interaction(streams, padding), velocity)
