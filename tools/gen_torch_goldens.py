#!/usr/bin/python3
"""PyTorch goldens for m2c's nn / optim layers (issue 2). Run by hand:

    /usr/bin/python3 tools/gen_torch_goldens.py [--out tests/data/nn]

Writes safetensors files (with a tiny writer of its own below: json + struct, so no
`safetensors` package is needed) whose __metadata__ names this script, the torch and numpy
versions and the seed. Every tensor is keyed by name; the C++ tests in tests/nn and tests/optim
load them by name. Files:

  layers.safetensors    per case <case>.{input, param.<state-dict name>, output, dy,
                        grad.input, grad.param.<name>}: Linear, Embedding, LayerNorm, Conv1d,
                        ConvTranspose1d, the Bailando attention, a pre-LN block and a 2-block
                        stack with the 3x3 tiled block-causal mask (dropout off), all float32.
                        dy is a random upstream gradient: grads are those of sum(dy * output).
  init_stats.safetensors  moments of PyTorch's default initialisation of big layers.
  optim.safetensors     10-step Adam (L2 weight decay) and AdamW trajectories of a small MLP
                        with MultiStepLR and clip_grad_norm_: per step the loss, the pre-clip
                        total grad norm, the lr used, the pre-clip grads and the params after.
  schedules.safetensors MultiStepLR and LinearLR->CosineAnnealingLR (SequentialLR) lrs.
  safetensors_python.safetensors  a small file from this independent writer (io tests).

The layers are written here from the architecture description (REFERENCE.md §3.1), with
PyTorch's state-dict names (ln1, attn.{query,key,value,proj}, ln2, mlp.0, mlp.2).
"""
import argparse
import json
import math
import os
import struct

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

SEED = 1234
SCRIPT = "tools/gen_torch_goldens.py"

DTYPES = {torch.float32: ("F32", "<f4"), torch.float64: ("F64", "<f8"), torch.int64: ("I64", "<i8"),
          torch.int32: ("I32", "<i4"), torch.uint8: ("U8", "|u1")}


def write_safetensors(path, tensors, metadata, pad=True, reverse=False):
    """tensors: dict name -> torch tensor. Offsets follow insertion order (reversed if asked)."""
    names = list(tensors.keys())
    if reverse:
        names = names[::-1]
    header, blobs, off = {}, [], 0
    for n in names:
        t = tensors[n].detach().contiguous().cpu()
        code, descr = DTYPES[t.dtype]
        b = t.numpy().astype(descr, copy=False).tobytes(order="C")
        header[n] = {"dtype": code, "shape": list(t.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    header["__metadata__"] = {k: str(v) for k, v in metadata.items()}
    h = json.dumps(header, separators=(",", ":")).encode()
    if pad:
        h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)


def meta(description):
    return {"generator": SCRIPT, "torch": torch.__version__, "numpy": np.__version__,
            "seed": SEED, "description": description}


# ---- the Bailando-style transformer block, mask given by the caller ----
class SelfAttention(nn.Module):
    def __init__(self, c, n_head, pdrop=0.0):
        super().__init__()
        self.key = nn.Linear(c, c)
        self.query = nn.Linear(c, c)
        self.value = nn.Linear(c, c)
        self.attn_drop = nn.Dropout(pdrop)
        self.resid_drop = nn.Dropout(pdrop)
        self.proj = nn.Linear(c, c)
        self.n_head = n_head

    def forward(self, x, allowed):
        B, T, C = x.shape
        h = self.n_head
        k = self.key(x).view(B, T, h, C // h).transpose(1, 2)
        q = self.query(x).view(B, T, h, C // h).transpose(1, 2)
        v = self.value(x).view(B, T, h, C // h).transpose(1, 2)
        att = (q @ k.transpose(-2, -1)) * (1.0 / math.sqrt(k.size(-1)))
        att = att.masked_fill(~allowed, float("-inf"))
        att = self.attn_drop(F.softmax(att, dim=-1))
        y = (att @ v).transpose(1, 2).contiguous().view(B, T, C)
        return self.resid_drop(self.proj(y))


class Block(nn.Module):
    def __init__(self, c, n_head, pdrop=0.0):
        super().__init__()
        self.ln1 = nn.LayerNorm(c)
        self.ln2 = nn.LayerNorm(c)
        self.attn = SelfAttention(c, n_head, pdrop)
        self.mlp = nn.Sequential(nn.Linear(c, 4 * c), nn.GELU(), nn.Linear(4 * c, c), nn.Dropout(pdrop))

    def forward(self, x, allowed):
        x = x + self.attn(self.ln1(x), allowed)
        return x + self.mlp(self.ln2(x))


class Stack(nn.Module):
    def __init__(self, c, n_head, n_blocks):
        super().__init__()
        self.blocks = nn.ModuleList([Block(c, n_head) for _ in range(n_blocks)])

    def forward(self, x, allowed):
        for b in self.blocks:
            x = b(x, allowed)
        return x


def block_causal(t, streams=3):
    pos = torch.arange(streams * t) % t
    return pos[None, :] <= pos[:, None]  # (T, T): query i may see key j iff j%t <= i%t


def perturb_(module, g):
    """Non-default LayerNorm affine values so their gradients are exercised non-trivially."""
    for m in module.modules():
        if isinstance(m, nn.LayerNorm):
            with torch.no_grad():
                m.weight.copy_(1.0 + 0.3 * torch.randn(m.weight.shape, generator=g))
                m.bias.copy_(0.2 * torch.randn(m.bias.shape, generator=g))


def run_case(out, name, module, x, g, forward=None, x_is_index=False):
    forward = forward or (lambda m, inp: m(inp))
    if not x_is_index:
        x = x.clone().requires_grad_(True)
    y = forward(module, x)
    dy = torch.randn(y.shape, generator=g)
    module.zero_grad()
    (y * dy).sum().backward()
    out[f"{name}.input"] = x.detach()
    for pn, p in module.state_dict().items():
        out[f"{name}.param.{pn}"] = p.detach().clone()
    out[f"{name}.output"] = y.detach()
    out[f"{name}.dy"] = dy
    if not x_is_index:
        out[f"{name}.grad.input"] = x.grad.detach()
    for pn, p in module.named_parameters():
        out[f"{name}.grad.param.{pn}"] = p.grad.detach().clone()


def gen_layers(path):
    g = torch.Generator().manual_seed(SEED)
    torch.manual_seed(SEED)
    out = {}
    run_case(out, "linear", nn.Linear(5, 4), torch.randn(2, 3, 5, generator=g), g)
    run_case(out, "linear_nobias", nn.Linear(5, 4, bias=False), torch.randn(7, 5, generator=g), g)
    emb = nn.Embedding(10, 4)
    idx = torch.tensor([[1, 3, 3], [9, 0, 1]], dtype=torch.int64)
    run_case(out, "embedding", emb, idx, g, x_is_index=True)
    ln = nn.LayerNorm(6)
    perturb_(ln, g)
    run_case(out, "layernorm", ln, 2.0 * torch.randn(2, 3, 6, generator=g) + 1.0, g)
    run_case(out, "conv1d_a", nn.Conv1d(3, 4, 3, stride=2, padding=1, dilation=2),
             torch.randn(2, 3, 11, generator=g), g)
    run_case(out, "conv1d_b", nn.Conv1d(3, 5, 4, stride=2, padding=1), torch.randn(2, 3, 8, generator=g), g)
    run_case(out, "conv1d_c", nn.Conv1d(4, 3, 3, stride=1, padding=3, dilation=3),
             torch.randn(1, 4, 9, generator=g), g)
    run_case(out, "convt_a", nn.ConvTranspose1d(3, 4, 4, stride=2, padding=1),
             torch.randn(2, 3, 5, generator=g), g)
    run_case(out, "convt_b", nn.ConvTranspose1d(3, 2, 3, stride=2, padding=1, output_padding=1, bias=False),
             torch.randn(2, 3, 4, generator=g), g)
    # Attention, block and 2-block stack: C 16, 4 heads, 3 streams of t tokens.
    t = 4
    allowed = block_causal(t)
    run_case(out, "attention", SelfAttention(16, 4), torch.randn(2, 3 * t, 16, generator=g), g,
             forward=lambda m, inp: m(inp, allowed))
    blk = Block(16, 4)
    perturb_(blk, g)
    run_case(out, "block", blk, torch.randn(2, 3 * t, 16, generator=g), g,
             forward=lambda m, inp: m(inp, allowed))
    t2 = 5
    allowed2 = block_causal(t2)
    stk = Stack(16, 4, 2)
    perturb_(stk, g)
    run_case(out, "transformer2", stk, torch.randn(2, 3 * t2, 16, generator=g), g,
             forward=lambda m, inp: m(inp, allowed2))
    out["transformer2.allowed"] = allowed2.to(torch.uint8)
    write_safetensors(path, out, meta("nn layer forward/backward goldens; dy random upstream grad; "
                                      "attention/block t=4, transformer2 t=5, C=16, 4 heads, dropout off"))


def gen_init_stats(path):
    torch.manual_seed(SEED)
    out = {}
    layers = {
        "linear": nn.Linear(300, 200),            # fan_in 300
        "conv1d": nn.Conv1d(40, 60, 5),           # fan_in 40*5
        "convt": nn.ConvTranspose1d(40, 60, 4),   # torch's fan_in = weight.size(1)*k = 60*4
        "embedding": nn.Embedding(500, 64),
        "layernorm": nn.LayerNorm(64),
    }
    for name, m in layers.items():
        for pn, p in m.named_parameters():
            v = p.detach().double().flatten()
            out[f"{name}.{pn}.absmax"] = v.abs().max()
            out[f"{name}.{pn}.mean"] = v.mean()
            out[f"{name}.{pn}.std"] = v.std(unbiased=False)
            out[f"{name}.{pn}.numel"] = torch.tensor(v.numel(), dtype=torch.int64)
    write_safetensors(path, out, meta("moments of PyTorch's default init: Linear(300,200), Conv1d(40,60,5), "
                                      "ConvTranspose1d(40,60,4), Embedding(500,64), LayerNorm(64)"))


class Mlp(nn.Module):
    def __init__(self):
        super().__init__()
        self.fc1 = nn.Linear(6, 8)
        self.fc2 = nn.Linear(8, 3)

    def forward(self, x):
        return self.fc2(torch.tanh(self.fc1(x)))


OPTIM_CASES = {
    # name: (optimizer class, kwargs, milestones, gamma, max_norm)
    "adam": (torch.optim.Adam, dict(lr=0.05, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.01), [3, 6], 0.5, 0.5),
    "adamw": (torch.optim.AdamW, dict(lr=0.05, betas=(0.5, 0.999), eps=1e-8, weight_decay=0.1), [4, 7], 0.3, 0.4),
}


def gen_optim(path):
    g = torch.Generator().manual_seed(SEED)
    torch.manual_seed(SEED)
    base = Mlp()
    x = torch.randn(16, 6, generator=g)
    y = torch.randn(16, 3, generator=g)
    out = {"x": x, "y": y}
    for pn, p in base.state_dict().items():
        out[f"init.{pn}"] = p.clone()
    for case, (cls, kw, milestones, gamma, max_norm) in OPTIM_CASES.items():
        m = Mlp()
        m.load_state_dict(base.state_dict())
        opt = cls(m.parameters(), **kw)
        sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=milestones, gamma=gamma)
        for k in range(1, 11):
            opt.zero_grad()
            loss = F.mse_loss(m(x), y)
            loss.backward()
            pre = {pn: p.grad.detach().clone() for pn, p in m.named_parameters()}
            norm = torch.nn.utils.clip_grad_norm_(m.parameters(), max_norm)
            lr = opt.param_groups[0]["lr"]
            opt.step()
            sched.step()
            out[f"{case}.step{k}.loss"] = loss.detach()
            out[f"{case}.step{k}.grad_norm"] = norm.detach()
            out[f"{case}.step{k}.lr"] = torch.tensor(lr, dtype=torch.float64)
            for pn, gr in pre.items():
                out[f"{case}.step{k}.grad.{pn}"] = gr
            for pn, p in m.named_parameters():
                out[f"{case}.step{k}.param.{pn}"] = p.detach().clone()
        for pn, p in m.named_parameters():
            st = opt.state[p]
            out[f"{case}.final.exp_avg.{pn}"] = st["exp_avg"].clone()
            out[f"{case}.final.exp_avg_sq.{pn}"] = st["exp_avg_sq"].clone()
        out[f"{case}.config"] = torch.tensor([kw["lr"], kw["betas"][0], kw["betas"][1], kw["eps"],
                                              kw["weight_decay"], gamma, max_norm], dtype=torch.float64)
        out[f"{case}.milestones"] = torch.tensor(milestones, dtype=torch.int64)
    # Tiny gradients (~eps): the update depends on eps being outside the sqrt.
    for case, cls in (("tiny_adam", torch.optim.Adam), ("tiny_adamw", torch.optim.AdamW)):
        w = nn.Parameter(torch.tensor([1.0, -0.5, 0.25, 2.0]))
        opt = cls([w], lr=0.1, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.01)
        grads = torch.tensor([[1e-8, -2e-8, 3e-9, 0.0], [-1e-8, 5e-9, 3e-9, 1e-7], [2e-8, 0.0, -4e-9, 1e-9]])
        out[f"{case}.init"] = w.detach().clone()
        out[f"{case}.grads"] = grads
        for k in range(3):
            w.grad = grads[k].clone()
            opt.step()
            out[f"{case}.step{k + 1}"] = w.detach().clone()
    desc = "tiny_adam/tiny_adamw: lr 0.1, betas (0.9, 0.999), eps 1e-8, wd 0.01, 3 steps of given grads; "
    desc += "; ".join(f"{c}: {v[0].__name__}({v[1]}), MultiStepLR({v[2]}, {v[3]}), clip {v[4]}"
                     for c, v in OPTIM_CASES.items())
    write_safetensors(path, out, meta("10-step trajectories of Mlp 6-8(tanh)-3, mse loss, full batch 16; "
                                      "config = [lr, beta1, beta2, eps, wd, gamma, max_norm]; " + desc))


def gen_schedules(path):
    out = {}
    p = [nn.Parameter(torch.zeros(1))]
    opt = torch.optim.SGD(p, lr=0.1)
    s = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[5, 12, 20], gamma=0.3)
    lrs = []
    for _ in range(30):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        s.step()
    out["multistep.lr"] = torch.tensor(lrs, dtype=torch.float64)
    out["multistep.params"] = torch.tensor([0.1, 0.3], dtype=torch.float64)
    out["multistep.milestones"] = torch.tensor([5, 12, 20], dtype=torch.int64)
    opt = torch.optim.SGD(p, lr=0.2)
    warm = torch.optim.lr_scheduler.LinearLR(opt, start_factor=0.1, end_factor=1.0, total_iters=5)
    cos = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=25, eta_min=1e-3)
    s = torch.optim.lr_scheduler.SequentialLR(opt, [warm, cos], milestones=[5])
    lrs = []
    for _ in range(30):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        s.step()
    out["warmup_cosine.lr"] = torch.tensor(lrs, dtype=torch.float64)
    # base_lr, start_factor, warmup, total, eta_min
    out["warmup_cosine.params"] = torch.tensor([0.2, 0.1, 5, 30, 1e-3], dtype=torch.float64)
    write_safetensors(path, out, meta("lr per epoch 0..29 (the lr used during that epoch): MultiStepLR(lr 0.1, "
                                      "[5,12,20], 0.3); SequentialLR(LinearLR(0.1, 1.0, 5), "
                                      "CosineAnnealingLR(T_max 25, eta_min 1e-3), milestones [5]) at lr 0.2"))


def gen_python_file(path):
    out = {"c": torch.tensor(0.1, dtype=torch.float64),
           "b.idx": torch.tensor([-1, 0, 7, 1 << 40], dtype=torch.int64),
           "a": torch.arange(6, dtype=torch.float32).reshape(2, 3) * 0.5}
    # Unpadded header, offsets in reverse insertion order, no CRC: what other writers produce.
    write_safetensors(path, out, {"generator": SCRIPT, "torch": torch.__version__}, pad=False, reverse=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "tests", "data", "nn"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    torch.set_num_threads(1)
    gen_layers(os.path.join(a.out, "layers.safetensors"))
    gen_init_stats(os.path.join(a.out, "init_stats.safetensors"))
    gen_optim(os.path.join(a.out, "optim.safetensors"))
    gen_schedules(os.path.join(a.out, "schedules.safetensors"))
    gen_python_file(os.path.join(a.out, "safetensors_python.safetensors"))
    print("wrote goldens to", os.path.abspath(a.out))


if __name__ == "__main__":
    main()
