#!/usr/bin/python3
"""The README's training-step speed table in one command.

Runs `m2c_bench train-step --compare-torch --rounds R` for every model x size x precision cell
(m2c and the PyTorch script of ../shared/bench interleaved round by round, PyTorch under bf16
autocast for the bf16 cells) and prints one markdown table: the m2c and PyTorch medians, the
median of the per-round ratios (PyTorch ms / m2c ms: > 1 means m2c is faster), the per-round
ratios, and both peak RSS figures. Needs python3-torch (tools/run with M2C_WITH_BENCH=1).

  bench/speed_table.py [--bench build/m2c_bench] [--rounds 3] [--models gpt,pose_vqvae,m2c]
                       [--sizes tiny,small,full] [--precisions fp32,bf16] [--threads 2] [--contend N]
                       [--json F]
"""
import argparse
import json
import subprocess
import sys
import time


def steps_for(size):
    return {"tiny": 10, "small": 5, "full": 3}[size]


def run_cell(bench, model, size, precision, rounds, threads, contend):
    cmd = [bench, "train-step", "--model", model, "--size", size, "--precision", precision,
           "--threads", str(threads), "--steps", str(steps_for(size)), "--rounds", str(rounds),
           "--contend", str(contend), "--compare-torch"]
    t0 = time.time()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    line = [l for l in out.splitlines() if l.startswith("{")][-1]
    r = json.loads(line)
    r["wall_s"] = time.time() - t0
    return r


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bench", default="build/m2c_bench")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--models", default="gpt,pose_vqvae,m2c")
    ap.add_argument("--sizes", default="tiny,small,full")
    ap.add_argument("--precisions", default="fp32,bf16")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--contend", type=int, default=0,
                    help="busy-loop processes beside every cell (m2c_bench train-step --contend)")
    ap.add_argument("--json", default="", help="also write every cell's bench output to this file")
    a = ap.parse_args()
    cells = []
    for model in a.models.split(","):
        for size in a.sizes.split(","):
            for precision in a.precisions.split(","):
                r = run_cell(a.bench, model, size, precision, a.rounds, a.threads, a.contend)
                cells.append(r)
                print(f"# {model} {size} {precision}: m2c {r['ms_per_step_median']:.1f} ms, "
                      f"torch {r.get('torch_ms_per_step_median', float('nan')):.1f} ms, "
                      f"ratio {r.get('speed_ratio_torch_over_m2c', float('nan')):.2f} ({r['wall_s']:.0f} s)",
                      file=sys.stderr, flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(cells, f, indent=1)
    print("| model | size | precision | m2c ms | PyTorch ms | PyTorch / m2c | per round | peak RSS MiB m2c / PyTorch |")
    print("|---|---|---|---:|---:|---:|---|---|")
    for r in cells:
        rounds = ", ".join(f"{x['speed_ratio']:.2f}" for x in r.get("rounds", []) if "speed_ratio" in x)
        tms = r.get("torch_ms_per_step_median")
        ratio = r.get("speed_ratio_torch_over_m2c")
        trss = r.get("torch_peak_rss_mb")
        print(f"| {r['model']} | {r['size']} | {r['precision']} | {r['ms_per_step_median']:.1f} | "
              f"{'-' if tms is None else f'{tms:.1f}'} | {'-' if ratio is None else f'**{ratio:.2f}**'} | {rounds} | "
              f"{r['peak_rss_mb']:.0f} / {'-' if trss is None else f'{trss:.0f}'} |")


if __name__ == "__main__":
    main()
