#!/usr/bin/python3
"""PyTorch goldens for m2c's models layer (issue 5). Run by hand:

    /usr/bin/python3 tools/gen_model_goldens.py [--out tests/data/models]

Builds tiny instances of the three models with the reference's module structure, so that the
state-dict names are Bailando's (REFERENCE.md §2-§3) or, for M2C / SM-GPT, m2c's documented ones
(REFERENCE.md §6 defaults), and writes one safetensors file per case (tiny writer below: json +
struct, no `safetensors` package needed). Every file holds, by name:

  param.<state-dict name>   the weights (and buffers: codebooks, attention masks, norm stats)
  input.*                   the batch
  out.*                     outputs (reconstructions, logits, codes)
  loss.*                    each loss term and the total
  grad.<state-dict name>    d total / d param at step 0 (train mode, dropout 0)
  ema.*                     (pose VQ-VAE) one EMA codebook update: the encoder output z_e, the
                            random replacement rows k_rand it used, k / k_sum / k_elem after

Files: pose_vqvae.safetensors (SepVQVAE, stage 1), pose_vqvae_root.safetensors (SepVQVAER,
stage 2, root-velocity decoder), m2c.safetensors (music VQ-VAE with new-norm statistics),
gpt_dense.safetensors (CrossCondGPT2, dense music entry), gpt_codes_rs.safetensors (codes
entry + residual sampling, with the reparameterisation noise eps given). The modules are written
here from the architecture descriptions in REFERENCE.md, not copied.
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

SEED = 20240605
SCRIPT = "tools/gen_model_goldens.py"
SMPL_DOWN = [0, 1, 2, 4, 5, 7, 8, 10, 11]
SMPL_UP = [3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23]

DTYPES = {torch.float32: ("F32", "<f4"), torch.float64: ("F64", "<f8"), torch.int64: ("I64", "<i8")}


def write_safetensors(path, tensors, metadata):
    header, blobs, off = {}, [], 0
    for n, t in tensors.items():
        t = t.detach().contiguous().cpu()
        code, descr = DTYPES[t.dtype]
        b = t.numpy().astype(descr, copy=False).tobytes(order="C")
        header[n] = {"dtype": code, "shape": list(t.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    header["__metadata__"] = {k: str(v) for k, v in metadata.items()}
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * ((8 - len(h) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)))
        f.write(h)
        for b in blobs:
            f.write(b)


def meta(description, config):
    return {"generator": SCRIPT, "torch": torch.__version__, "numpy": np.__version__,
            "seed": SEED, "description": description, "config": json.dumps(config)}


def dump_model(out, model, with_grads=True):
    for n, t in model.state_dict().items():
        out["param." + n] = t.clone()
    if with_grads:
        for n, p in model.named_parameters():
            if p.grad is not None:
                out["grad." + n] = p.grad.clone()


# ---------------------------------------------------------------- pose VQ-VAE (REFERENCE §2.2)
class ResConv1DBlock(nn.Module):
    def __init__(self, w, dilation):
        super().__init__()
        self.model = nn.Sequential(nn.ReLU(), nn.Conv1d(w, w, 3, 1, dilation, dilation), nn.ReLU(),
                                   nn.Conv1d(w, w, 1, 1, 0))

    def forward(self, x):
        return x + self.model(x)


class Resnet1D(nn.Module):
    def __init__(self, w, depth, growth, reverse=False):
        super().__init__()
        blocks = [ResConv1DBlock(w, growth ** d) for d in range(depth)]
        if reverse:
            blocks = blocks[::-1]
        self.model = nn.Sequential(*blocks)

    def forward(self, x):
        return self.model(x)


class EncoderConvBlock(nn.Module):
    def __init__(self, c_in, emb, down_t, width, depth, growth):
        super().__init__()
        blocks = [nn.Sequential(nn.Conv1d(c_in if i == 0 else width, width, 4, 2, 1),
                                Resnet1D(width, depth, growth)) for i in range(down_t)]
        blocks.append(nn.Conv1d(width, emb, 3, 1, 1))
        self.model = nn.Sequential(*blocks)

    def forward(self, x):
        return self.model(x)


class Encoder(nn.Module):
    def __init__(self, c_in, emb, down_t, width, depth, growth):
        super().__init__()
        self.level_blocks = nn.ModuleList([EncoderConvBlock(c_in, emb, down_t, width, depth, growth)])

    def forward(self, x):
        return self.level_blocks[0](x)


class DecoderConvBlock(nn.Module):
    def __init__(self, emb, down_t, width, depth, growth):
        super().__init__()
        blocks = [nn.Conv1d(emb, width, 3, 1, 1)]
        for i in range(down_t):
            blocks.append(nn.Sequential(Resnet1D(width, depth, growth, reverse=True),
                                        nn.ConvTranspose1d(width, emb if i == down_t - 1 else width, 4, 2, 1)))
        self.model = nn.Sequential(*blocks)

    def forward(self, x):
        return self.model(x)


class Decoder(nn.Module):
    def __init__(self, c_out, emb, down_t, width, depth, growth):
        super().__init__()
        self.level_blocks = nn.ModuleList([DecoderConvBlock(emb, down_t, width, depth, growth)])
        self.out = nn.Conv1d(emb, c_out, 3, 1, 1)

    def forward(self, x):
        return self.out(self.level_blocks[0](x))


class BottleneckBlock(nn.Module):
    """EMA k-means codebook (REFERENCE §2.3). k is a buffer; k_sum / k_elem plain attributes."""

    def __init__(self, k_bins, emb, mu):
        super().__init__()
        self.k_bins, self.emb, self.mu, self.threshold = k_bins, emb, mu, 1.0
        self.register_buffer("k", torch.zeros(k_bins, emb))
        self.k_sum = None
        self.k_elem = None
        self.last = {}

    def set_k(self, k):
        self.k.copy_(k)
        self.k_sum = self.k.clone()
        self.k_elem = torch.ones(self.k_bins)

    def tile(self, x):
        d, ew = x.shape
        if d < self.k_bins:
            reps = (self.k_bins + d - 1) // d
            x = x.repeat(reps, 1)
            x = x + torch.randn_like(x) * (0.01 / np.sqrt(ew))
        return x

    def forward(self, z, training):
        n, w, t = z.shape
        x = z.permute(0, 2, 1).reshape(-1, w)
        dist = (x ** 2).sum(-1, keepdim=True) - 2 * x @ self.k.t() + (self.k.t() ** 2).sum(0, keepdim=True)
        _, codes = dist.min(-1)
        xd = F.embedding(codes, self.k)
        if training:
            with torch.no_grad():
                xv = x.detach()
                onehot = torch.zeros(self.k_bins, xv.shape[0])
                onehot.scatter_(0, codes.view(1, -1), 1)
                ksum_new = onehot @ xv
                kelem_new = onehot.sum(-1)
                y = self.tile(xv)
                k_rand = y[torch.randperm(y.shape[0])][: self.k_bins]
                self.k_sum = self.mu * self.k_sum + (1.0 - self.mu) * ksum_new
                self.k_elem = self.mu * self.k_elem + (1.0 - self.mu) * kelem_new
                usage = (self.k_elem.view(-1, 1) >= self.threshold).float()
                self.last = dict(z_e=xv.clone(), k_rand=k_rand.clone(), codes=codes.clone())
                self.k.copy_(usage * (self.k_sum / self.k_elem.view(-1, 1)) + (1 - usage) * k_rand)
        commit = torch.norm(xd.detach() - x) ** 2 / np.prod(x.shape)
        xd = x + (xd - x).detach()
        return codes.view(n, t), xd.view(n, t, w).permute(0, 2, 1), commit


class Bottleneck(nn.Module):
    def __init__(self, k_bins, emb, mu):
        super().__init__()
        self.level_blocks = nn.ModuleList([BottleneckBlock(k_bins, emb, mu)])


def l1(a, b):
    return (a - b).abs().mean()


class VQVAE(nn.Module):
    def __init__(self, c, hp, root=False):
        super().__init__()
        args = (hp["emb_width"], hp["down_t"], hp["width"], hp["depth"], hp["growth"])
        self.encoders = nn.ModuleList([Encoder(c, *args)])
        self.decoders = nn.ModuleList([Decoder(c, *args)])
        if root:
            self.decoders_root = nn.ModuleList([Decoder(3, *args)])
        self.bottleneck = Bottleneck(hp["l_bins"], hp["emb_width"], hp["l_mu"])
        self.hp = hp

    def forward(self, x, training):                  # x (N, T, C) -> x_out, loss, terms, codes
        z = self.encoders[0](x.permute(0, 2, 1))
        codes, zq, commit = self.bottleneck.level_blocks[0](z, training)
        if not training:
            zq = zq.detach()
        y = self.decoders[0](zq).permute(0, 2, 1)
        rec = l1(x, y)
        vel = l1(y[:, 1:] - y[:, :-1], x[:, 1:] - x[:, :-1])
        acc = l1(y[:, 2:] + y[:, :-2] - 2 * y[:, 1:-1], x[:, 2:] + x[:, :-2] - 2 * x[:, 1:-1])
        loss = rec + self.hp["commit"] * commit + self.hp["vel"] * vel + self.hp["acc"] * acc
        return y, loss, dict(recons=rec, commit=commit, velocity=vel, acceleration=acc), codes, z

    def forward_root(self, x):                        # stage 2 (VQVAER): only decoders_root learns
        with torch.no_grad():
            xz = x.clone()
            xz[:, :, :3] = 0
            z = self.encoders[0](xz.permute(0, 2, 1))
            codes, zq, _ = self.bottleneck.level_blocks[0](z, False)
        y = self.decoders[0](zq).permute(0, 2, 1)
        v = self.decoders_root[0](zq).permute(0, 2, 1)
        tgt = x[:, :, :3]
        rec = l1(tgt, v)
        acc = l1(v[:, 1:] - v[:, :-1], tgt[:, 1:] - tgt[:, :-1])
        y = torch.cat([v, y[:, :, 3:]], 2)
        return y, rec + self.hp["acc"] * acc, dict(recons=rec, acceleration=acc), codes


class SepVQVAE(nn.Module):
    def __init__(self, hp, root=False):
        super().__init__()
        self.vqvae_up = VQVAE(len(SMPL_UP) * 3, hp)
        self.vqvae_down = VQVAE(len(SMPL_DOWN) * 3, hp, root=root)


def split(x):
    b, t, _ = x.shape
    j = x.view(b, t, 24, 3)
    return j[:, :, SMPL_UP].reshape(b, t, -1), j[:, :, SMPL_DOWN].reshape(b, t, -1)


def merge(up, down):
    b, t, _ = up.shape
    out = torch.zeros(b, t, 24, 3)
    out[:, :, SMPL_UP] = up.reshape(b, t, -1, 3)
    out[:, :, SMPL_DOWN] = down.reshape(b, t, -1, 3)
    return out.view(b, t, 72)


def random_motion(b, t, g):
    """Smooth random joint tracks (cumulative sums), root-relative scale of a body (metres)."""
    steps = torch.randn(b, t, 72, generator=g) * 0.02
    base = torch.randn(b, 1, 72, generator=g) * 0.3
    return base + torch.cumsum(steps, 1)


def init_codebook_from(block, z, g):
    """k := random rows of the encoder output + small noise (a stand-in for Bailando's init_k)."""
    x = z.permute(0, 2, 1).reshape(-1, z.shape[1]).detach()
    idx = torch.randint(0, x.shape[0], (block.k_bins,), generator=g)
    block.set_k(x[idx] + 0.05 * torch.randn(block.k_bins, x.shape[1], generator=g))


def gen_pose(out_dir):
    hp = dict(width=12, emb_width=8, l_bins=16, l_mu=0.99, commit=0.02, down_t=3, depth=3,
              growth=3, vel=1.0, acc=1.0)
    B, T = 2, 32
    g = torch.Generator().manual_seed(SEED)
    torch.manual_seed(SEED)
    model = SepVQVAE(hp)
    x = random_motion(B, T, g)
    x[:, :, 0:3] = 0  # stage 1: root dims zeroed
    xu, xd = split(x)
    with torch.no_grad():
        for vq, xh in ((model.vqvae_up, xu), (model.vqvae_down, xd)):
            init_codebook_from(vq.bottleneck.level_blocks[0], vq.encoders[0](xh.permute(0, 2, 1)), g)
    out = {}
    dump_model(out, model, with_grads=False)  # the weights before the step (k before the update)
    yu, lu, tu, cu, zu = model.vqvae_up(xu, True)
    yd, ld, td, cd, zd = model.vqvae_down(xd, True)
    loss = 0.5 * (lu + ld)
    loss.backward()
    for n, p in model.named_parameters():
        out["grad." + n] = p.grad.clone()
    out["input.motion"] = x
    out["out.motion"] = merge(yu, yd).detach()
    out["out.codes_up"] = cu
    out["out.codes_down"] = cd
    out["loss.total"] = loss.detach()
    for half, terms, l in (("up", tu, lu), ("down", td, ld)):
        out[f"loss.{half}"] = l.detach()
        for k, v in terms.items():
            out[f"loss.{half}.{k}"] = v.detach()
    for half, vq in (("up", model.vqvae_up), ("down", model.vqvae_down)):
        blk = vq.bottleneck.level_blocks[0]
        out[f"ema.{half}.z_e"] = blk.last["z_e"]
        out[f"ema.{half}.k_rand"] = blk.last["k_rand"]
        out[f"ema.{half}.k"] = blk.k.clone()
        out[f"ema.{half}.k_sum"] = blk.k_sum.clone()
        out[f"ema.{half}.k_elem"] = blk.k_elem.clone()
    cfg = dict(hp, batch=B, frames=T)
    write_safetensors(os.path.join(out_dir, "pose_vqvae.safetensors"), out,
                      meta("SepVQVAE stage 1, tiny; one train-mode step (loss 0.5 (L_up + L_down)); "
                           "k_sum = k, k_elem = 1 before the step", cfg))

    # ---- stage 2: SepVQVAER with the root-velocity decoder
    torch.manual_seed(SEED + 1)
    model2 = SepVQVAE(hp, root=True)
    sd = {k: v for k, v in model.state_dict().items()}
    missing = model2.load_state_dict(sd, strict=False)
    assert all(m.startswith("vqvae_down.decoders_root") for m in missing.missing_keys)
    x2 = random_motion(B, T, g)
    vel = torch.randn(B, T, 3, generator=g).cumsum(1) * 0.01
    x2[:, :, 0:3] = vel
    out2 = {}
    dump_model(out2, model2, with_grads=False)
    xu2, xd2 = split(x2)
    with torch.no_grad():
        yu2, _, _, cu2, _ = model2.vqvae_up(xu2, False)
    y2, l2, t2, cd2 = model2.vqvae_down.forward_root(xd2)
    l2.backward()
    for n, p in model2.named_parameters():
        if p.grad is not None:
            out2["grad." + n] = p.grad.clone()
    out2["input.motion"] = x2
    out2["out.motion"] = merge(yu2, y2).detach()
    out2["out.codes_up"] = cu2
    out2["out.codes_down"] = cd2
    out2["loss.total"] = l2.detach()
    for k, v in t2.items():
        out2[f"loss.down.{k}"] = v.detach()
    write_safetensors(os.path.join(out_dir, "pose_vqvae_root.safetensors"), out2,
                      meta("SepVQVAER stage 2, tiny; up eval, down encoder/bottleneck no-grad eval; "
                           "only vqvae_down.decoders_root gets gradients", cfg))


# ---------------------------------------------------------------- M2C music VQ-VAE (REFERENCE §6)
class M2CEncoder(nn.Module):
    def __init__(self, n_feat, width, depth, growth, head):
        super().__init__()
        self.model = nn.Sequential(nn.Conv1d(n_feat, width, 3, 1, 1), Resnet1D(width, depth, growth))
        self.head1 = nn.Conv1d(width, head, 3, 1, 1)
        self.head2 = nn.Conv1d(width, head, 3, 1, 1)

    def forward(self, x):
        h = self.model(x)
        return self.head1(h), self.head2(h)


class M2CDecoder(nn.Module):
    def __init__(self, n_feat, width, depth, growth, head):
        super().__init__()
        self.model = nn.Sequential(nn.Conv1d(2 * head, width, 3, 1, 1),
                                   Resnet1D(width, depth, growth, reverse=True),
                                   nn.Conv1d(width, n_feat, 3, 1, 1))

    def forward(self, x):
        return self.model(x)


class M2C(nn.Module):
    def __init__(self, hp):
        super().__init__()
        self.hp = hp
        args = (hp["n_feat"], hp["width"], hp["depth"], hp["growth"], hp["code_dim"])
        self.encoder = M2CEncoder(*args)
        self.codebook1 = nn.Embedding(hp["n_codes"], hp["code_dim"])
        self.codebook2 = nn.Embedding(hp["n_codes"], hp["code_dim"])
        self.decoder = M2CDecoder(*args)
        self.norm = nn.Module()
        self.norm.register_buffer("mean", torch.zeros(hp["n_feat"]))
        self.norm.register_buffer("std", torch.ones(hp["n_feat"]))

    def quantise(self, h, cb):                        # h (N, D, T) -> codes (N, T), zq, commit, cbl
        n, d, t = h.shape
        x = h.permute(0, 2, 1).reshape(-1, d)
        w = cb.weight
        dist = (x ** 2).sum(-1, keepdim=True) - 2 * x @ w.t() + (w ** 2).sum(-1)[None]
        codes = dist.argmin(-1)
        e = cb(codes)
        # paper eq. 3-4: mean over frames of the squared L2 norm
        commit = ((x - e.detach()) ** 2).sum(-1).mean()
        cbl = ((x.detach() - e) ** 2).sum(-1).mean()
        zq = x + (e - x).detach()
        return codes.view(n, t), zq.view(n, t, d).permute(0, 2, 1), commit, cbl

    def forward(self, m):                             # m (N, T, 438) raw features
        xn = (m - self.norm.mean) / self.norm.std
        h1, h2 = self.encoder(xn.permute(0, 2, 1))
        c1, q1, cm1, cb1 = self.quantise(h1, self.codebook1)
        c2, q2, cm2, cb2 = self.quantise(h2, self.codebook2)
        y = self.decoder(torch.cat([q1, q2], 1)).permute(0, 2, 1)
        rec = (y - xn).abs().mean()
        commit, cbl = cm1 + cm2, cb1 + cb2
        hp = self.hp
        loss = rec + hp["alpha"] * (hp["commit"] * commit + hp["codebook"] * cbl)
        return y, (c1, c2), loss, dict(recons=rec, commit=commit, codebook=cbl)


def gen_m2c(out_dir):
    hp = dict(n_feat=438, width=16, depth=3, growth=3, code_dim=55, n_codes=55, alpha=1.0,
              commit=1.0, codebook=1.0)
    B, T = 2, 8
    g = torch.Generator().manual_seed(SEED + 10)
    torch.manual_seed(SEED + 10)
    model = M2C(hp)
    with torch.no_grad():
        k = hp["n_codes"]
        model.codebook1.weight.uniform_(-1.0 / k, 1.0 / k)
        model.codebook2.weight.uniform_(-1.0 / k, 1.0 / k)
    scale = torch.exp(torch.randn(438, generator=g) * 1.5)
    offset = torch.randn(438, generator=g) * 10
    train_songs = [offset + scale * torch.randn(n, 438, generator=g) for n in (13, 7, 21)]
    allf = torch.cat(train_songs, 0).double()
    mean = allf.mean(0)
    std = allf.std(0, unbiased=False)
    model.norm.mean.copy_(mean.float())
    model.norm.std.copy_(std.float())
    m = offset + scale * torch.randn(B, T, 438, generator=g)
    out = {}
    dump_model(out, model, with_grads=False)
    y, (c1, c2), loss, terms = model(m)
    loss.backward()
    for n, p in model.named_parameters():
        out["grad." + n] = p.grad.clone()
    for i, s in enumerate(train_songs):
        out[f"input.train_song{i}"] = s
    out["input.music"] = m
    out["out.recon"] = y.detach()
    out["out.codes1"] = c1
    out["out.codes2"] = c2
    out["out.norm_mean"] = mean.float()
    out["out.norm_std"] = std.float()
    out["loss.total"] = loss.detach()
    for k2, v in terms.items():
        out["loss." + k2] = v.detach()
    write_safetensors(os.path.join(out_dir, "m2c.safetensors"), out,
                      meta("M2C music VQ-VAE, tiny width; new norm from 3 train songs (ddof 0); "
                           "L1 rec in normalised space + alpha (commit + codebook), eq. 2-4", dict(hp, batch=B, frames=T)))


# ---------------------------------------------------------------- CrossCondGPT2 (REFERENCE §3) + SM-GPT (§6)
class Attn(nn.Module):
    def __init__(self, c, n_head, block):
        super().__init__()
        self.key = nn.Linear(c, c)
        self.query = nn.Linear(c, c)
        self.value = nn.Linear(c, c)
        self.proj = nn.Linear(c, c)
        self.register_buffer("mask", torch.tril(torch.ones(block, block)).view(1, 1, block, block))
        self.n_head = n_head

    def forward(self, x):
        B, T, C = x.shape
        h = self.n_head
        k = self.key(x).view(B, T, h, C // h).transpose(1, 2)
        q = self.query(x).view(B, T, h, C // h).transpose(1, 2)
        v = self.value(x).view(B, T, h, C // h).transpose(1, 2)
        t = T // 3
        att = (q @ k.transpose(-2, -1)) * (1.0 / math.sqrt(k.size(-1)))
        att = att.masked_fill(self.mask[:, :, :t, :t].repeat(1, 1, 3, 3) == 0, float("-inf"))
        att = F.softmax(att, dim=-1)
        y = (att @ v).transpose(1, 2).contiguous().view(B, T, C)
        return self.proj(y)


class Block(nn.Module):
    def __init__(self, c, n_head, block):
        super().__init__()
        self.ln1 = nn.LayerNorm(c)
        self.ln2 = nn.LayerNorm(c)
        self.attn = Attn(c, n_head, block)
        self.mlp = nn.Sequential(nn.Linear(c, 4 * c), nn.GELU(), nn.Linear(4 * c, c), nn.Dropout(0.0))

    def forward(self, x):
        x = x + self.attn(self.ln1(x))
        return x + self.mlp(self.ln2(x))


def gpt_init(m):
    if isinstance(m, (nn.Linear, nn.Embedding)):
        m.weight.data.normal_(0.0, 0.02)
        if isinstance(m, nn.Linear) and m.bias is not None:
            m.bias.data.zero_()
    elif isinstance(m, nn.LayerNorm):
        m.bias.data.zero_()
        m.weight.data.fill_(1.0)


class GptBase(nn.Module):
    def __init__(self, hp):
        super().__init__()
        c = hp["n_embd"]
        self.tok_emb_up = nn.Embedding(hp["vocab_up"], c)
        self.tok_emb_down = nn.Embedding(hp["vocab_down"], c)
        self.pos_emb = nn.Parameter(torch.zeros(1, 3 * hp["block_size"], c))
        if hp["music_entry"] == "dense":
            self.cond_emb = nn.Linear(hp["n_music"], c)
        else:
            self.code_emb1 = nn.Embedding(hp["n_codes"], c)
            self.code_emb2 = nn.Embedding(hp["n_codes"], c)
        if hp["res_sampling"]:
            self.samp_enc = nn.Sequential(nn.Linear(c, c), nn.GELU(), nn.Linear(c, c))
            self.samp_prior = nn.Linear(c, 2 * c)
            self.samp_post = nn.Linear(2 * c, 2 * c)
        self.blocks = nn.Sequential(*[Block(c, hp["n_head"], hp["block_size"]) for _ in range(hp["n_layer_base"])])
        self.hp = hp
        self.apply(gpt_init)

    def forward(self, up, down, music, tgt_up=None, tgt_down=None, eps=None):
        b, t = up.shape
        bs = self.hp["block_size"]
        eu, ed = self.tok_emb_up(up), self.tok_emb_down(down)
        if self.hp["music_entry"] == "dense":
            e = self.cond_emb(music)
        else:
            e = self.code_emb1(music[..., 0]) + self.code_emb2(music[..., 1])
        kl = None
        if self.hp["res_sampling"]:
            h = self.samp_enc(e + eu + ed)
            c = h.shape[-1]
            pr = self.samp_prior(h)
            mu_p, lv_p = pr[..., :c], pr[..., c:]
            if tgt_up is not None:
                yemb = self.tok_emb_up(tgt_up) + self.tok_emb_down(tgt_down)
                po = self.samp_post(torch.cat([h, yemb], -1))
                mu_q, lv_q = po[..., :c], po[..., c:]
                z = mu_q + torch.exp(0.5 * lv_q) * eps
                kl = 0.5 * (lv_p - lv_q + (torch.exp(lv_q) + (mu_q - mu_p) ** 2) / torch.exp(lv_p) - 1)
                kl = kl.sum(-1).mean()
            else:
                z = mu_p + torch.exp(0.5 * lv_p) * eps
            e = h + z
        x = torch.cat([e, eu, ed], 1)
        pos = torch.cat([self.pos_emb[:, :t], self.pos_emb[:, bs:bs + t], self.pos_emb[:, 2 * bs:2 * bs + t]], 1)
        return self.blocks(x + pos), kl


class GptHead(nn.Module):
    def __init__(self, hp):
        super().__init__()
        c = hp["n_embd"]
        self.blocks = nn.Sequential(*[Block(c, hp["n_head"], hp["block_size"]) for _ in range(hp["n_layer_head"])])
        self.ln_f = nn.LayerNorm(c)
        self.head_up = nn.Linear(c, hp["vocab_up"], bias=False)
        self.head_down = nn.Linear(c, hp["vocab_down"], bias=False)
        self.apply(gpt_init)

    def forward(self, x):
        x = self.ln_f(self.blocks(x))
        t = x.shape[1] // 3
        return self.head_up(x[:, t:2 * t]), self.head_down(x[:, 2 * t:])


class CrossCondGPT2(nn.Module):
    def __init__(self, hp):
        super().__init__()
        self.gpt_base = GptBase(hp)
        self.gpt_head = GptHead(hp)


def gen_gpt(out_dir, name, music_entry, res_sampling):
    hp = dict(block_size=8, n_embd=32, n_head=4, n_layer_base=2, n_layer_head=1, vocab_up=16,
              vocab_down=16, n_music=438, n_codes=55, music_entry=music_entry,
              res_sampling=res_sampling, w_kl=0.5)
    B = 2
    g = torch.Generator().manual_seed(SEED + (20 if music_entry == "dense" else 30))
    torch.manual_seed(SEED + (20 if music_entry == "dense" else 30))
    model = CrossCondGPT2(hp)
    with torch.no_grad():  # pos_emb is zero-initialised in Bailando; random here to test the slices
        model.gpt_base.pos_emb.normal_(0.0, 0.1, generator=g)
        if res_sampling:  # larger prior/posterior weights than N(0, 0.02), so KL is not ~0
            for m in (model.gpt_base.samp_prior, model.gpt_base.samp_post):
                m.weight.normal_(0.0, 0.3, generator=g)
                m.bias.normal_(0.0, 0.1, generator=g)
    out = {}
    dump_model(out, model, with_grads=False)
    c = hp["n_embd"]
    # training forward at t = block_size: codes[:, :t] -> codes[:, 1:t+1]
    t = hp["block_size"]
    codes_up = torch.randint(0, hp["vocab_up"], (B, t + 1), generator=g)
    codes_down = torch.randint(0, hp["vocab_down"], (B, t + 1), generator=g)
    if music_entry == "dense":
        music = torch.randn(B, t, hp["n_music"], generator=g)
    else:
        music = torch.randint(0, hp["n_codes"], (B, t, 2), generator=g)
    x_up, x_down = codes_up[:, :t], codes_down[:, :t]
    y_up, y_down = codes_up[:, 1:], codes_down[:, 1:]
    eps = torch.randn(B, t, c, generator=g)
    feat, kl = model.gpt_base(x_up, x_down, music, y_up, y_down, eps)
    lu, ld = model.gpt_head(feat)
    ce_up = F.cross_entropy(lu.reshape(-1, hp["vocab_up"]), y_up.reshape(-1))
    ce_down = F.cross_entropy(ld.reshape(-1, hp["vocab_down"]), y_down.reshape(-1))
    loss = ce_up + ce_down
    if kl is not None:
        loss = loss + hp["w_kl"] * kl
        out["loss.kl"] = kl.detach()
    loss.backward()
    for n, p in model.named_parameters():
        out["grad." + n] = p.grad.clone()
    out["input.x_up"], out["input.x_down"] = x_up, x_down
    out["input.y_up"], out["input.y_down"] = y_up, y_down
    out["input.music"] = music
    if res_sampling:
        out["input.eps"] = eps
    out["out.logits_up"], out["out.logits_down"] = lu.detach(), ld.detach()
    out["loss.ce_up"], out["loss.ce_down"], out["loss.total"] = ce_up.detach(), ce_down.detach(), loss.detach()
    # a shorter context (t = 5), eval: the sampling step's last-position logits (prior z if on)
    t2 = 5
    with torch.no_grad():
        su = torch.randint(0, hp["vocab_up"], (B, t2), generator=g)
        sd = torch.randint(0, hp["vocab_down"], (B, t2), generator=g)
        sm = (torch.randn(B, t2, hp["n_music"], generator=g) if music_entry == "dense"
              else torch.randint(0, hp["n_codes"], (B, t2, 2), generator=g))
        seps = torch.randn(B, t2, c, generator=g)
        f2, _ = model.gpt_base(su, sd, sm, None, None, seps)
        l2u, l2d = model.gpt_head(f2)
    out["input.step_up"], out["input.step_down"], out["input.step_music"] = su, sd, sm
    if res_sampling:
        out["input.step_eps"] = seps
    out["out.step_logits_up"], out["out.step_logits_down"] = l2u[:, -1], l2d[:, -1]
    write_safetensors(os.path.join(out_dir, f"{name}.safetensors"), out,
                      meta(f"CrossCondGPT2 tiny, music entry {music_entry}, residual sampling "
                           f"{res_sampling}; loss CE_up + CE_down (+ w_kl KL); dropout 0", dict(hp, batch=B)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "..", "tests", "data", "models"))
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    torch.set_num_threads(1)
    gen_pose(a.out)
    gen_m2c(a.out)
    gen_gpt(a.out, "gpt_dense", "dense", False)
    gen_gpt(a.out, "gpt_codes_rs", "codes", True)
    with open(os.path.join(a.out, "README.md"), "w") as f:
        f.write("# models goldens\n\n@generated by tools/gen_model_goldens.py (torch %s, numpy %s, seed %d).\n"
                "See the script's docstring for the contents; each file's __metadata__ holds its config.\n"
                % (torch.__version__, np.__version__, SEED))


if __name__ == "__main__":
    main()
