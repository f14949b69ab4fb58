"""A hand-fused inference path of a trained PhyPushEstimator (same numbers, fewer ops).

Single-push latency on a CPU is dominated by per-operator overhead, not arithmetic, so the
eval path folds every linear map that has no nonlinearity in between and runs both property
streams as one batch of block matrices:

- input: z = v * (w sqrt(d)) + (b sqrt(d) + PE)                      one fused multiply-add
- pooling: with the query fixed after training, the attention logits are
  G W_K^T q' + const = R (W_b^T W_K^T q') + const, where R = ReLU(H W_a^T + b_a) is the
  stream MLP's hidden layer (the constant drops out of the softmax), and since the weights
  sum to one the context is (alpha R) W_b^T + b_b. The value, output and stream-MLP output
  projections are therefore folded into the head's first Linear.
- streams: the two streams' hidden layers side by side (one matmul), block-diagonal score
  and head matrices, so mass and mu come out of one chain of ~12 ops.
- encoder layers: one call per layer of ``torch._transformer_encoder_layer_fwd``, the
  kernel behind ``nn.TransformerEncoderLayer``'s eval fast path (whose Python-side checks
  would cost more than the layer itself at batch 1). The op is private, so it is used only
  after it reproduced the plain path on a probe input; otherwise the layers run as QKV
  projection + SDPA + layer norms.

``FusedEstimator(model)`` copies the folded weights (it does not track later training) and
runs on the CPU. Outputs match ``model.eval()`` to float32 rounding (tests check 1e-5).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from phypush_model.model import EstimatorOutput, PhyPushEstimator, PropertyStream


def _fold_stream(stream: PropertyStream) -> dict[str, torch.Tensor]:
    """One stream's MLP + pooling + head as (w_in, b_in, score, w1, b1, w2, b2)."""
    pool, (mlp_in, _, mlp_out), (head_in, _, head_out) = stream.pool, stream.mlp, stream.head
    d = pool.q_proj.out_features
    q = pool.q_proj(pool.sharpness * pool.query).reshape(d)  # (d,)
    w_k, w_v = pool.kv_proj.weight[:d], pool.kv_proj.weight[d:]  # (d, d) each
    b_v = pool.kv_proj.bias[d:]
    # pooled = ((alpha R) W_b^T + b_b) W_V^T + b_V) W_O^T + b_O, then the head's first Linear W_1
    chain = head_in.weight @ pool.out.weight @ w_v  # (head_hidden, d)
    return {"w_in": mlp_in.weight.T, "b_in": mlp_in.bias,  # (d, hidden), (hidden,)
            "score": mlp_out.weight.T @ (w_k.T @ q) / math.sqrt(d),  # (hidden,)
            "w1": (chain @ mlp_out.weight).T,  # (hidden, head_hidden)
            "b1": chain @ mlp_out.bias + head_in.weight @ (pool.out.weight @ b_v + pool.out.bias)
            + head_in.bias,
            "w2": head_out.weight.T, "b2": head_out.bias}  # (head_hidden, 1), (1,)


class _FusedStreams(nn.Module):
    """S property streams at once: (B, T, d) -> logits (B, S), attention (B, T, S)."""

    def __init__(self, streams: list[PropertyStream]):
        super().__init__()
        with torch.no_grad():
            f = [_fold_stream(s) for s in streams]
            hidden = f[0]["b_in"].shape[0]
            self.register_buffer("w_in", torch.cat([x["w_in"] for x in f], 1).contiguous())  # (d, S h)
            self.register_buffer("b_in", torch.cat([x["b_in"] for x in f]).contiguous())
            self.register_buffer("score", torch.block_diag(*[x["score"][:, None] for x in f]))  # (S h, S)
            self.register_buffer("pick", torch.block_diag(*[torch.ones(1, hidden)] * len(f)))  # (S, S h)
            self.register_buffer("w1", torch.block_diag(*[x["w1"] for x in f]))  # (S h, S hh)
            self.register_buffer("b1", torch.cat([x["b1"] for x in f]).contiguous())
            self.register_buffer("w2", torch.block_diag(*[x["w2"] for x in f]))  # (S hh, S)
            self.register_buffer("b2", torch.cat([x["b2"] for x in f]).contiguous())

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        B, T, d = h.shape
        r = torch.relu(torch.addmm(self.b_in, h.reshape(B * T, d), self.w_in)).view(B, T, -1)  # (B, T, S h)
        alpha = torch.softmax(r @ self.score, dim=1)  # (B, T, S)
        context = ((alpha.transpose(1, 2) @ r) * self.pick).sum(1)  # (B, S h): stream s reads block s
        logits = torch.addmm(self.b2, F.gelu(torch.addmm(self.b1, context, self.w1)), self.w2)  # (B, S)
        return logits, alpha


class FusedEstimator(nn.Module):
    """Inference-only twin of a PhyPushEstimator: velocity (B, T) -> EstimatorOutput."""

    def __init__(self, model: PhyPushEstimator):
        super().__init__()
        cfg = self.cfg = model.cfg
        scale = math.sqrt(cfg.d_model)
        with torch.no_grad():
            self.register_buffer("w_embed", (model.embed.weight[:, 0] * scale).clone())  # (d,)
            self.register_buffer("b_embed", (model.embed.bias * scale + model.pos).clone())  # (T, d)
        # per layer, nn.Linear layout (out, in): qkv, out-proj, norm1, ff1, ff2, norm2
        self.layers = [tuple(t.detach().clone() for t in (
            layer.attn.qkv.weight, layer.attn.qkv.bias, layer.attn.out.weight, layer.attn.out.bias,
            layer.norm1.weight, layer.norm1.bias, layer.ff1.weight, layer.ff1.bias,
            layer.ff2.weight, layer.ff2.bias, layer.norm2.weight, layer.norm2.bias))
            for layer in model.layers]
        self.eps = model.layers[0].norm1.eps if model.layers else 1e-5
        self.kinds = [k for k, s in (("mass", model.mass), ("mu", model.friction)) if s is not None]
        self.streams = _FusedStreams([s for s in (model.mass, model.friction) if s is not None])
        self.native = self._native_matches()
        self.eval()

    def _native_matches(self) -> bool:
        if getattr(torch, "_transformer_encoder_layer_fwd", None) is None or not self.layers:
            return False
        probe = torch.randn(2, self.cfg.window_len, self.cfg.d_model,
                            generator=torch.Generator().manual_seed(0))
        with torch.inference_mode():
            try:
                return bool(torch.allclose(self._encode_native(probe), self._encode_plain(probe), atol=1e-4))
            except RuntimeError:
                return False

    def _encode_plain(self, z: torch.Tensor) -> torch.Tensor:
        B, T, d = z.shape
        n_heads = self.cfg.n_heads
        for (w_qkv, b_qkv, w_o, b_o, g1, be1, w_f1, b_f1, w_f2, b_f2, g2, be2) in self.layers:
            q, k, v = F.linear(z, w_qkv, b_qkv).view(B, T, 3, n_heads, d // n_heads).permute(2, 0, 3, 1, 4)
            y = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(B, T, d)
            z = F.layer_norm(F.linear(y, w_o, b_o).add_(z), (d,), g1, be1, self.eps)
            f = F.linear(torch.relu(F.linear(z, w_f1, b_f1)), w_f2, b_f2)
            z = F.layer_norm(f.add_(z), (d,), g2, be2, self.eps)
        return z

    def _encode_native(self, z: torch.Tensor) -> torch.Tensor:
        d, n_heads = self.cfg.d_model, self.cfg.n_heads
        for (w_qkv, b_qkv, w_o, b_o, g1, be1, w_f1, b_f1, w_f2, b_f2, g2, be2) in self.layers:
            z = torch._transformer_encoder_layer_fwd(
                z, d, n_heads, w_qkv, b_qkv, w_o, b_o, False, False, self.eps,
                g1, be1, g2, be2, w_f1, b_f1, w_f2, b_f2, None, None)
        return z

    def forward(self, velocity_mps: torch.Tensor) -> EstimatorOutput:
        B, T = velocity_mps.shape
        bias = self.b_embed if T == self.b_embed.shape[0] else self.b_embed[:T]
        z = torch.addcmul(bias, velocity_mps.unsqueeze(2), self.w_embed)  # (B, T, d)
        h = self._encode_native(z) if self.native else self._encode_plain(z)
        logits, alpha = self.streams(h)  # (B, S), (B, T, S)
        if len(self.kinds) == 2:  # the usual co-estimator: no NaN placeholders to build
            return EstimatorOutput(self.cfg.mass_scale_kg * F.softplus(logits[:, 0]),
                                   torch.sigmoid(logits[:, 1]), alpha[:, :, 0], alpha[:, :, 1])
        nan_b, nan_bt = velocity_mps.new_full((B,), math.nan), torch.full_like(velocity_mps, math.nan)
        if self.kinds == ["mass"]:
            return EstimatorOutput(self.cfg.mass_scale_kg * F.softplus(logits[:, 0]), nan_b,
                                   alpha[:, :, 0], nan_bt)
        return EstimatorOutput(nan_b, torch.sigmoid(logits[:, 0]), nan_bt, alpha[:, :, 0])
