#!/usr/bin/env python3
"""Golden fixtures for the eval layer (tests/data/eval/), run by hand:

    /usr/bin/python3 tools/gen_eval_golden.py

Writes, with numpy/scipy from Debian 12 (versions recorded in tests/data/eval/README.md):
  * gauss_{f32,f64}_{in,out}.npy + gauss_lengths.npy: scipy.ndimage.gaussian_filter(x, 5)
    (mode reflect, truncate 4) on random signals of several lengths, including ones shorter than
    the radius (repeated reflection), concatenated.
  * fid_cases.json + fid_<case>_{a,b}.npy: FID computed exactly as Bailando's calc_fid (np.cov,
    scipy.linalg.sqrtm of the product, the 1e-3 imaginary rule, real part), for a full-rank
    case and for rank-deficient ones (fewer samples than dimensions on either side).
  * kinetic_short_{motion,features}.npy: the kinetic features of 3-, 4- and 5-frame motions by
    a line-by-line transcription of Bailando's kinetic.py/utils.py formulas (which reproduces
    tests/data/reference/metrics/features bit for bit, checked below before writing).
Seed 20240607.
"""
import json
import os
import sys

import numpy as np
import scipy
from scipy import linalg
from scipy.ndimage import gaussian_filter

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", "eval")
REF = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", "reference",
                   "metrics")
rng = np.random.default_rng(20240607)


def kinetic(P, dt=1 / 60.0):
    """Bailando's kinetic features (precedence bug kept), numpy dtype semantics preserved."""
    T = len(P)
    out = []
    for j in range(P.shape[1]):
        h = v = e = 0.0
        for i in range(1, T):
            av = np.zeros(3)
            c = 0
            for w in range(-2, 3):
                if i + w - 1 < 0 or i + w >= T:
                    continue
                av += P[i + w][j] - P[i + w - 1][j]
                c += 1
            a = av / (c * dt)
            h += np.linalg.norm(a[[0, 2]]) ** 2
            v += np.linalg.norm(a[[1]]) ** 2
            acc = np.zeros(3)
            c = 0
            for w in range(-2, 3):
                if i + w - 1 < 0 or i + w + 1 >= T:
                    continue
                v2 = (P[i + w + 1][j] - P[i + w][j]) / dt
                v1 = P[i + w][j] - P[i + w - 1][j] / dt
                acc += (v2 - v1) / dt
                c += 1
            e += np.linalg.norm(acc / c)
        out += [h / (T - 1.0), v / (T - 1.0), e / (T - 1.0)]
    return np.array(out, dtype=np.float32)


def calc_fid(a, b):
    mu1, mu2 = np.mean(a, axis=0), np.mean(b, axis=0)
    s1, s2 = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    diff = mu1 - mu2
    covmean, _ = linalg.sqrtm(s1.dot(s2), disp=False)
    if not np.isfinite(covmean).all():
        off = np.eye(s1.shape[0]) * 1e-5
        covmean = linalg.sqrtm((s1 + off).dot(s2 + off))
    if np.iscomplexobj(covmean):
        if not np.allclose(np.diagonal(covmean).imag, 0, atol=1e-3):
            covmean = covmean.real
    return complex(diff.dot(diff) + np.trace(s1) + np.trace(s2) - 2 * np.trace(covmean))


def main():
    os.makedirs(OUT, exist_ok=True)
    # Self-check of the kinetic transcription against the reference features.
    for stem in ["gt_001_groove", "pred_10_calm"]:
        X = np.load(os.path.join(REF, "gt" if stem.startswith("gt") else "pred", stem + ".npy"))
        X = X[:1200] - X[0:1, 0:1]
        ref = np.load(os.path.join(REF, "features", stem + ".kinetic.npy"))
        if not np.array_equal(kinetic(X), ref):
            sys.exit("kinetic transcription does not reproduce " + stem)

    lengths = [1, 2, 3, 5, 20, 21, 40, 41, 100, 559]
    np.save(os.path.join(OUT, "gauss_lengths.npy"), np.array(lengths, dtype=np.int64))
    for dt, tag in [(np.float32, "f32"), (np.float64, "f64")]:
        xs = [(rng.random(n) * 0.05 + 0.01).astype(dt) for n in lengths]
        ys = [gaussian_filter(x, 5) for x in xs]
        np.save(os.path.join(OUT, f"gauss_{tag}_in.npy"), np.concatenate(xs))
        np.save(os.path.join(OUT, f"gauss_{tag}_out.npy"), np.concatenate(ys))

    cases = {}
    for name, na, nb, d in [("full_rank", 30, 40, 8), ("pred_rank_deficient", 5, 40, 8),
                            ("gt_rank_deficient", 30, 6, 8), ("both_rank_deficient", 4, 6, 8)]:
        a = rng.standard_normal((na, d)).astype(np.float32)
        b = (rng.standard_normal((nb, d)) * 1.3 + 0.2).astype(np.float32)
        np.save(os.path.join(OUT, f"fid_{name}_a.npy"), a)
        np.save(os.path.join(OUT, f"fid_{name}_b.npy"), b)
        f = calc_fid(a, b)
        cases[name] = {"n_a": na, "n_b": nb, "dim": d, "fid_real": f.real, "fid_imag": f.imag}

    motions, feats = [], []
    for T in [3, 4, 5]:
        P = (rng.standard_normal((T, 24, 3)) * 0.05 + np.array([0.1, 0.9, -0.2])).astype(np.float32)
        P = P - P[0:1, 0:1]
        motions.append(P)
        feats.append(kinetic(P))
    np.save(os.path.join(OUT, "kinetic_short_motion.npy"), np.concatenate(motions))
    np.save(os.path.join(OUT, "kinetic_short_features.npy"), np.stack(feats))

    meta = {"generator": "tools/gen_eval_golden.py", "seed": 20240607, "numpy": np.__version__,
            "scipy": scipy.__version__, "python": sys.version.split()[0],
            "gauss_sigma": 5, "kinetic_short_frames": [3, 4, 5], "fid_cases": cases}
    with open(os.path.join(OUT, "golden.json"), "w") as f:
        json.dump(meta, f, indent=1)
    print(json.dumps(meta, indent=1))


if __name__ == "__main__":
    main()
