#!/usr/bin/env python3
"""Our networks against PyTorch's, side by side in one sitting, on this CPU.

    python3 scripts/bench_vs_pytorch.py                    # every case, 3 rounds
    python3 scripts/bench_vs_pytorch.py unet_b2 vit512 --rounds 5 --json out.json

Each round runs every case once as ours (`bench_sd` / `bench_dino --child CASE`) and once as
the peer (`../shared/tools/peers/bench.py CASE`), alternating, each in a fresh process with one
warm-up run, so both columns see the same machine state; the table gives the medians over the
rounds of the timed run and of the peak RSS, and the ratio ours / PyTorch. Set up the peer first
(`PY=$(../shared/tools/peers/setup.sh)`, a few minutes, about 6 GB) and build ours
(`cargo build --release -p artic3d-diffusion --examples`). Nothing else should run meanwhile.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
PEERS = os.path.normpath(os.path.join(ROOT, "..", "shared", "tools", "peers"))
# peer case -> (our benchmark, our case)
CASES = {
    "unet_b2": ("bench_sd", "unet_b2"),
    "vae_enc512": ("bench_sd", "vae_enc512"),
    "vae_dec64": ("bench_sd", "vae_dec64"),
    "clip_text": ("bench_sd", "clip_text"),
    "vit512": ("bench_dino", "standard512"),
    "vit1024q": ("bench_dino", "highres1024"),
    "dass": ("bench_sd", "dass"),
}


def ours(bench, case, target, reference=False):
    exe = os.path.join(target, "release", "examples", bench)
    env = dict(os.environ, ARTIC3D_REFERENCE_OPS="1" if reference else "0")
    out = subprocess.run([exe, "--child", case, "--runs", "1", "--warmup", "1"], capture_output=True, text=True, env=env)
    line = next((l for l in out.stdout.splitlines() if l.startswith("RESULT")), None)
    if line is None:
        raise RuntimeError(f"{bench} {case} failed:\n{out.stderr[-2000:]}")
    kv = dict(w.split("=", 1) for w in line.split()[2:] if "=" in w)
    return float(kv["median"]), float(kv["peak_mib"])


def peer(python, case):
    out = subprocess.run(
        [python, os.path.join(PEERS, "bench.py"), case, "--runs", "1", "--warmup", "1", "--threads", "2"],
        capture_output=True,
        text=True,
    )
    line = next((l for l in out.stdout.splitlines() if l.startswith("RESULT")), None)
    if line is None:
        raise RuntimeError(f"peer {case} failed:\n{out.stderr[-2000:]}")
    r = json.loads(line[len("RESULT"):])
    return float(r["wall_median_s"]), float(r["peak_rss_MiB"])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cases", nargs="*", default=list(CASES), help=f"peer case names ({', '.join(CASES)})")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--python", default=os.environ.get("PY", "/tmp/artic3d-peers/torch/bin/python"))
    ap.add_argument("--target", default=os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")))
    ap.add_argument("--json", help="also write the rows here")
    ap.add_argument(
        "--with-reference",
        action="store_true",
        help="also time ours with Candle's reference ops (ARTIC3D_REFERENCE_OPS=1): the before column",
    )
    a = ap.parse_args()
    unknown = [c for c in a.cases if c not in CASES]
    if unknown:
        sys.exit(f"unknown case(s) {unknown}; known: {list(CASES)}")
    samples = {c: {"ours": [], "peer": [], "reference": []} for c in a.cases}
    for r in range(a.rounds):
        for c in a.cases:
            bench, case = CASES[c]
            samples[c]["ours"].append(ours(bench, case, a.target))
            samples[c]["peer"].append(peer(a.python, c))
            if a.with_reference:
                samples[c]["reference"].append(ours(bench, case, a.target, reference=True))
            o, p = samples[c]["ours"][-1], samples[c]["peer"][-1]
            print(f"round {r + 1} {c}: ours {o[0]:.2f} s {o[1]:.0f} MiB, PyTorch {p[0]:.2f} s {p[1]:.0f} MiB", file=sys.stderr)
    rows = []
    ref_head = " reference ops s | reference peak MiB |" if a.with_reference else ""
    print(f"| case | ours s | PyTorch s | time ratio | ours peak MiB | PyTorch peak MiB | memory ratio |{ref_head}")
    print("|---|---:|---:|---:|---:|---:|---:|" + ("---:|---:|" if a.with_reference else ""))
    for c in a.cases:
        med = lambda k, i: statistics.median(s[i] for s in samples[c][k])
        row = {
            "case": c,
            "ours_s": med("ours", 0),
            "peer_s": med("peer", 0),
            "ours_peak_mib": med("ours", 1),
            "peer_peak_mib": med("peer", 1),
            "rounds": a.rounds,
            "ours_runs_s": [s[0] for s in samples[c]["ours"]],
            "peer_runs_s": [s[0] for s in samples[c]["peer"]],
        }
        ref_cells = ""
        if a.with_reference:
            row["reference_s"] = med("reference", 0)
            row["reference_peak_mib"] = med("reference", 1)
            ref_cells = f" {row['reference_s']:.2f} | {row['reference_peak_mib']:.0f} |"
        rows.append(row)
        print(
            f"| {c} | {row['ours_s']:.2f} | {row['peer_s']:.2f} | {row['ours_s'] / row['peer_s']:.2f}× "
            f"| {row['ours_peak_mib']:.0f} | {row['peer_peak_mib']:.0f} | {row['ours_peak_mib'] / row['peer_peak_mib']:.2f}× |"
            + ref_cells
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
