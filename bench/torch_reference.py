#!/usr/bin/env python3
"""PyTorch reference of AoI-FusionNet (same layers, shapes and threads as crates/nn), timed
in alternation with `aoifusion bench train-step` / `aoifusion bench infer`.

Needs torch (only this script does). Usage, from the repository root after a release build:

    python3 bench/torch_reference.py --rounds 5 [--pooled] [--bin target/release/aoifusion]
    python3 bench/torch_reference.py --net lc-bilstm [--hidden 512]   # the paper preset

Each round times PyTorch (median of --repeat steps after two warm-up steps) and then runs the
Rust benchmark once (which reports its own median); the medians over rounds of both and their
ratio (burn / PyTorch: below 1 means burn is faster) are printed for a training step and for
inference. PyTorch timings vary between runs, hence the alternation and the medians.

--context-steps C gives every window C steps of input before it that the LSTM runs over
(aoifusion's `--context-steps`, default 40 there, 0 here: the issue's shapes).

--pooled applies the anchor encoder's second (linear) layer after the weighted mean over
anchors, as crates/nn does (the same function); without it the reference encodes every anchor
fully, as a direct transcription of the paper would.
"""

import argparse
import re
import statistics
import subprocess
import time

import torch
from torch import nn


class Mlp(nn.Module):
    def __init__(self, i, h, o):
        super().__init__()
        self.a = nn.Linear(i, h)
        self.b = nn.Linear(h, o)

    def forward(self, x):
        return self.b(torch.relu(self.a(x)))


class AoiFusionNet(nn.Module):
    def __init__(self, anchors, hidden=128, embed=3, alpha_min=0.8, pooled=False):
        super().__init__()
        h = hidden
        self.imu_encoder = Mlp(3, h, h)
        # per anchor: [held range, held range rate, exp(-tau / lambda), embedding]
        self.anchor_encoder = Mlp(3 + embed, h, h)
        self.embedding = nn.Parameter(torch.randn(anchors, embed) * 0.5)
        self.lambda_raw = nn.Parameter(torch.full((anchors,), 3.0))
        self.lstm = nn.LSTM(2 * h + 2, h, batch_first=True)
        self.gate = Mlp(2 * h + 1, h // 2, 1)
        self.head = Mlp(2 * h, h, 3)
        self.alpha_min = alpha_min
        self.pooled = pooled
        self.register_buffer("s", torch.tensor([0.5, 0.5, 0.3]))

    def forward(self, imu, rng, rate, aoi, mask, avail, context=0):
        b, t, a = rng.shape
        h_imu = self.imu_encoder(imu)
        lam = nn.functional.softplus(self.lambda_raw) + 1.0
        decay = torch.exp(-aoi / lam)
        emb = self.embedding.expand(b, t, a, -1)
        x = torch.cat([rng.unsqueeze(-1), rate.unsqueeze(-1), decay.unsqueeze(-1), emb], dim=-1)
        w = avail * decay
        den = w.sum(-1, keepdim=True)
        if self.pooled:
            r = torch.relu(self.anchor_encoder.a(x))
            pooled = (r * w.unsqueeze(-1)).sum(2)
            lin = self.anchor_encoder.b
            h_uwb = (pooled @ lin.weight.t() + lin.bias * den) / (den + 1e-6)
        else:
            h_a = self.anchor_encoder(x)
            h_uwb = (h_a * w.unsqueeze(-1)).sum(2) / (den + 1e-6)
        q_raw = mask.mean(-1, keepdim=True)
        q = (q_raw + w.mean(-1, keepdim=True)) * 0.5
        q_prior = torch.full_like(q, 0.6)
        z = torch.cat([h_imu, h_uwb, q, q_prior], dim=-1)
        h_rnn, _ = self.lstm(z)
        # the gate and the head only for the window steps, after the context steps
        h_rnn, h_imu, h_uwb, q, q_raw = (x[:, context:] for x in (h_rnn, h_imu, h_uwb, q, q_raw))
        alpha = torch.sigmoid(self.gate(torch.cat([h_imu, h_uwb, q], dim=-1)))
        alpha = torch.where(q_raw < 1e-6, alpha.clamp_min(self.alpha_min), alpha)
        h_att = h_imu * alpha + h_uwb * (1.0 - alpha)
        f = self.head(torch.cat([h_rnn, h_att], dim=-1))
        return torch.tanh(f / self.s) * self.s, alpha


class LcBiLstm(nn.Module):
    def __init__(self, hidden=64, layers=3):
        super().__init__()
        self.lstm = nn.LSTM(6, hidden, num_layers=layers, bidirectional=True, batch_first=True)
        self.head = nn.Linear(2 * hidden, 3)

    def forward(self, acc, pos):
        h, _ = self.lstm(torch.cat([acc, pos], dim=-1))
        return self.head(h)


def wmse(dp, target):
    w = torch.tensor([1.0, 1.0, 2.0])
    return ((dp - target) ** 2 * w).sum(-1).mean()


def huber(e, delta):
    a = e.abs()
    q = a.clamp(max=delta)
    return 0.5 * q * q + (a - q) * delta


def composite_loss(dp, target):
    inc = huber(dp - target, 0.05).mean()
    cum_err = dp.cumsum(1) - target.cumsum(1)
    cum = huber(cum_err, 1.0).mean()
    end = cum_err[:, -1, :].norm(dim=-1)
    return inc + 0.1 * cum + 0.1 * huber(end, 1.0).mean()


def batch(b, t, a, context=0):
    target = torch.randn(b, t, 3) * 0.1
    t += context
    mask = (torch.rand(b, t, a) < 0.6).float()
    aoi = torch.zeros(b, t, a)
    age = torch.full((b, a), 50.0)
    for k in range(t):
        age = torch.where(mask[:, k] > 0, torch.zeros_like(age), age + 1.0)
        aoi[:, k] = age
    return (
        torch.randn(b, t, 3) * 0.5,
        torch.randn(b, t, a),
        torch.randn(b, t, a),
        aoi,
        mask,
        torch.ones(b, t, a),
        target,
    )


def time_torch(args, train):
    torch.manual_seed(0)
    bilstm = args.net == "lc-bilstm"
    if bilstm:
        model = LcBiLstm(args.hidden)
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    else:
        model = AoiFusionNet(args.anchors, args.hidden, pooled=args.pooled)
        opt = torch.optim.AdamW(model.parameters(), lr=3e-4, weight_decay=1e-4)
    times = []
    for k in range(2 + args.repeat):
        imu, rng, rate, aoi, mask, avail, target = batch(
            args.batch, args.window, args.anchors, 0 if bilstm else args.context_steps)
        pos = torch.randn(args.batch, args.window, 3)
        start = time.perf_counter()
        if train and bilstm:
            loss = wmse(model(imu, pos), target)
            opt.zero_grad()
            loss.backward()
            opt.step()
        elif bilstm:
            with torch.no_grad():
                model(imu, pos)
        elif train:
            dp, _ = model(imu, rng, rate, aoi, mask, avail, args.context_steps)
            loss = composite_loss(dp, target)
            opt.zero_grad()
            loss.backward()
            opt.step()
        else:
            with torch.no_grad():
                model(imu, rng, rate, aoi, mask, avail, args.context_steps)
        if k >= 2:
            times.append(time.perf_counter() - start)
    return statistics.median(times)


def time_burn(args, target):
    out = subprocess.run(
        [args.bin, "bench", target, "--net", args.net, "--batch", str(args.batch),
         "--window", str(args.window), "--anchors", str(args.anchors),
         "--hidden", str(args.hidden), "--repeat", str(args.repeat),
         "--context-steps", str(0 if args.net == "lc-bilstm" else args.context_steps)],
        check=True, capture_output=True, text=True,
        env={"RAYON_NUM_THREADS": str(args.threads), "PATH": "/usr/bin:/bin"},
    ).stdout
    return float(re.search(r"median ([0-9.]+) s", out).group(1))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--window", type=int, default=200)
    p.add_argument("--anchors", type=int, default=6)
    p.add_argument("--net", default="aoi-fusionnet", choices=["aoi-fusionnet", "lc-bilstm"])
    p.add_argument("--hidden", type=int, default=None,
                   help="default 128 for aoi-fusionnet, 512 (the paper preset) for lc-bilstm")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--pooled", action="store_true")
    p.add_argument("--context-steps", type=int, default=0,
                   help="aoi-fusionnet: steps the LSTM runs over before each window (0: the "
                        "paper's windows; aoifusion's default is 40)")
    p.add_argument("--bin", default="target/release/aoifusion")
    args = p.parse_args()
    if args.hidden is None:
        args.hidden = 512 if args.net == "lc-bilstm" else 128
    torch.set_num_threads(args.threads)
    print(f"{args.net}: torch {torch.__version__}, {args.threads} threads, batch {args.batch}, "
          f"window {args.window}, context {args.context_steps}, anchors {args.anchors}, hidden {args.hidden}, "
          f"{'pooled' if args.pooled else 'per-anchor'} anchor encoder in the reference")
    for what, train in (("train-step", True), ("infer", False)):
        tt, tb = [], []
        for r in range(args.rounds):
            tt.append(time_torch(args, train))
            tb.append(time_burn(args, what))
            print(f"  {what} round {r + 1}: torch {tt[-1]:.4f} s, burn {tb[-1]:.4f} s")
        mt, mb = statistics.median(tt), statistics.median(tb)
        line = f"{what}: torch median {mt:.4f} s, burn median {mb:.4f} s, ratio burn/torch {mb / mt:.3f}"
        if not train:
            line += f" ({args.batch / mt:.0f} vs {args.batch / mb:.0f} windows/s)"
        print(line)


if __name__ == "__main__":
    main()
