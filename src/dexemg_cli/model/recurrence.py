"""The decoder recurrence (stacked LSTM + MLP head + pose integration) as one autograd node.

Training back-propagates through T* sequential steps with the previous pose fed back, so the
graph autograd would build has ~60 small nodes per step and its overhead dominates. Here the
forward runs without recording a graph, saves the gate activations, and the backward walks the
steps once by hand; weight gradients are a single matmul over all steps instead of one per
step. Inference (no gradient needed) runs the same forward code.

Gate layout follows nn.LSTM: rows [input, forget, cell, output] of each layer's weights.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

LEAKY_SLOPE = 0.01


def _forward(pre: Tensor, theta: Tensor, h0: Tensor, c0: Tensor, w_rec: list[Tensor],
             biases: list[Tensor | None], head: list[Tensor], scale: float, save: bool):
    """pre `(B, T, 4H)` layer-0 input projection of the frames; theta `(B, J)`; h0, c0
    `(L, B, H)`; w_rec[l] `(in_l + H, 4H)` with in_0 = J, in_l = H; biases[l] `(4H,)` for
    l ≥ 1; head = [A1 (H, M), b1, A2 (M, J), b2] or [A2 (H, J), b2] (linear head after a
    LeakyReLU when M = 0). Returns poses `(B, T, J)`, final (h, c, θ) and saved tensors.

    Inference (`save` False) also takes K stacked networks (`model.stacked`): a leading member
    dimension on every tensor, pre `(K, B, T, 4H)`, theta `(K, B, J)`, h0 / c0 `(L, K, B, H)`,
    weights `(K, in, out)` and biases `(K, 1, out)`; each step is then one batched matmul per
    layer for all K, as it is one matmul for one network."""
    n_layers, hd = h0.shape[0], h0.shape[-1]
    steps = pre.shape[-2]
    mm = torch.addmm if pre.dim() == 3 else torch.baddbmm
    hs, cs = list(h0.unbind(0)), list(c0.unbind(0))
    poses = []
    saved: dict[str, Any]  # per-layer lists of step tensors, and the head's
    saved = {"inp": [[] for _ in range(n_layers)], "act": [[] for _ in range(n_layers)],
             "c_prev": [[] for _ in range(n_layers)], "tanh_c": [[] for _ in range(n_layers)],
             "head_in": [], "z1": []}
    for t in range(steps):
        x = theta
        for layer in range(n_layers):
            inp = torch.cat([x, hs[layer]], dim=-1)
            bias = pre.select(-2, t) if layer == 0 else biases[layer]
            assert bias is not None  # only biases[0] is None, and layer 0 takes pre
            gates = mm(bias, inp, w_rec[layer])
            act = torch.sigmoid(gates)
            act[..., 2 * hd: 3 * hd] = torch.tanh(gates[..., 2 * hd: 3 * hd])
            c = act[..., hd: 2 * hd] * cs[layer] + act[..., :hd] * act[..., 2 * hd: 3 * hd]
            tc = torch.tanh(c)
            h = act[..., 3 * hd:] * tc
            if save:
                saved["inp"][layer].append(inp)
                saved["act"][layer].append(act)
                saved["c_prev"][layer].append(cs[layer])
                saved["tanh_c"][layer].append(tc)
            hs[layer], cs[layer] = h, c
            x = h
        if len(head) == 4:
            z1 = mm(head[1], x, head[0])
            a1 = F.leaky_relu(z1, LEAKY_SLOPE)
            v = mm(head[3], a1, head[2])
            if save:
                saved["head_in"].append(x)
                saved["z1"].append(z1)
        else:
            a1 = F.leaky_relu(x, LEAKY_SLOPE)
            v = mm(head[1], a1, head[0])
            if save:
                saved["z1"].append(x)
        theta = theta + scale * v
        poses.append(theta)
    out = torch.stack(poses, dim=-2) if poses else pre.new_zeros(*theta.shape[:-1], 0,
                                                                   theta.shape[-1])
    return out, torch.stack(hs), torch.stack(cs), theta, saved


class _Recurrence(torch.autograd.Function):
    @staticmethod
    def forward(ctx, pre, theta0, h0, c0, scale, n_layers, n_head, *params):
        w_rec = list(params[:n_layers])
        biases = [None] + list(params[n_layers: 2 * n_layers - 1])
        head = list(params[2 * n_layers - 1: 2 * n_layers - 1 + n_head])
        with torch.no_grad():
            poses, h, c, theta, saved = _forward(pre, theta0, h0, c0, w_rec, biases, head,
                                                 scale, True)
        ctx.scale, ctx.n_layers, ctx.n_head = scale, n_layers, n_head
        ctx.saved = saved
        ctx.save_for_backward(*params)
        ctx.mark_non_differentiable(h, c)
        return poses, h, c, theta

    @staticmethod
    def backward(ctx, d_poses, d_h, d_c, d_theta_final):
        params = ctx.saved_tensors
        n_layers, n_head, scale = ctx.n_layers, ctx.n_head, ctx.scale
        w_rec = list(params[:n_layers])
        head = list(params[2 * n_layers - 1: 2 * n_layers - 1 + n_head])
        s = ctx.saved
        steps = len(s["z1"])
        b = d_poses.shape[0]
        hd = s["tanh_c"][0][0].shape[1] if steps else 0
        d_theta = d_theta_final.clone() if d_theta_final is not None else \
            d_poses.new_zeros(b, d_poses.shape[2])
        dh = [d_poses.new_zeros(b, hd) for _ in range(n_layers)]
        dc = [d_poses.new_zeros(b, hd) for _ in range(n_layers)]
        # Filled from the last step back; every slot holds a Tensor before it is read.
        d_gates: list[list[Any]] = [[None] * steps for _ in range(n_layers)]
        d_v_all: list[Any] = [None] * steps
        d_z1_all: list[Any] = [None] * steps
        w_x = [w[: w.shape[0] - hd] for w in w_rec]
        w_h = [w[w.shape[0] - hd:] for w in w_rec]
        for t in range(steps - 1, -1, -1):
            d_theta = d_theta + d_poses[:, t]
            dv = scale * d_theta
            d_v_all[t] = dv
            z1 = s["z1"][t]
            slope = torch.where(z1 > 0, 1.0, LEAKY_SLOPE)
            if n_head == 4:
                dz1 = (dv @ head[2].t()) * slope
                d_z1_all[t] = dz1
                d_top = dz1 @ head[0].t()
            else:
                d_top = (dv @ head[0].t()) * slope
            d_in = d_top
            for layer in range(n_layers - 1, -1, -1):
                act = s["act"][layer][t]
                tc = s["tanh_c"][layer][t]
                i, f = act[:, :hd], act[:, hd: 2 * hd]
                g, o = act[:, 2 * hd: 3 * hd], act[:, 3 * hd:]
                dh_total = dh[layer] + d_in
                dc_total = dc[layer] + dh_total * o * (1 - tc * tc)
                dg_all = torch.cat([dc_total * g * i * (1 - i),
                                    dc_total * s["c_prev"][layer][t] * f * (1 - f),
                                    dc_total * i * (1 - g * g),
                                    dh_total * tc * o * (1 - o)], dim=1)
                d_gates[layer][t] = dg_all
                dh[layer] = dg_all @ w_h[layer].t()
                dc[layer] = dc_total * f
                d_in = dg_all @ w_x[layer].t()
            d_theta = d_theta + d_in
        grads_w, grads_b = [], []
        for layer in range(n_layers):
            g_all = torch.cat(d_gates[layer], dim=0)
            inp_all = torch.cat(s["inp"][layer], dim=0)
            grads_w.append(inp_all.t() @ g_all)
            if layer > 0:
                grads_b.append(g_all.sum(0))
        d_pre = torch.stack(d_gates[0], dim=1)
        dv_all = torch.cat(d_v_all, dim=0)
        if n_head == 4:
            z1_all = torch.cat(s["z1"], dim=0)
            a1_all = F.leaky_relu(z1_all, LEAKY_SLOPE)
            dz1_all = torch.cat(d_z1_all, dim=0)
            grads_head = [torch.cat(s["head_in"], 0).t() @ dz1_all, dz1_all.sum(0),
                          a1_all.t() @ dv_all, dv_all.sum(0)]
        else:
            a_all = F.leaky_relu(torch.cat(s["z1"], 0), LEAKY_SLOPE)
            grads_head = [a_all.t() @ dv_all, dv_all.sum(0)]
        ctx.saved = None
        return (d_pre, d_theta, None, None, None, None, None, *grads_w, *grads_b, *grads_head)


def run_recurrence(pre: Tensor, theta0: Tensor, h0: Tensor, c0: Tensor, w_rec: list[Tensor],
                   biases: list[Tensor | None], head: list[Tensor], scale: float
                   ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Poses `(B, T, J)` and the final (h, c, θ); differentiable in pre, θ₀ and the weights
    (not in h0 / c0, which always start at zero in training)."""
    if torch.is_grad_enabled() and (pre.requires_grad or any(w.requires_grad for w in w_rec)):
        n_layers = len(w_rec)
        return _Recurrence.apply(pre, theta0, h0, c0, scale, n_layers, len(head), *w_rec,
                                 *[b for b in biases[1:]], *head)
    poses, h, c, theta, _ = _forward(pre, theta0, h0, c0, w_rec, biases, head, scale, False)
    return poses, h, c, theta
