#!/usr/bin/env python3
"""Copies what a session must commit of a run tree under runs/out/ into runs/checkpoints/.

    python3 scripts/keep_runs.py runs/out/sweeps/apes_corridor runs/checkpoints/sweeps/apes_corridor

Every small file comes along (configs, summary.json, metrics.csv, plots, logs, prior
manifests, sweep.json); rerun recordings (*.rrd) and model files (*.bpk) never do. A run that
has not finished (a folder with config.toml and no summary.json) also keeps the checkpoint its
`checkpoints/latest` names, in the run folder and in each seed folder under it, so a fresh
clone can resume it (`cp -r` back, then the same command with `--resume`); a checkpoint larger
than --max-mb is left out with a note. Older checkpoints of the destination are removed, so
the repository holds one per unfinished run. Prints one JSON line: files copied, bytes, the
checkpoints kept and those left out.
"""
import argparse
import json
import shutil
import sys
from pathlib import Path

SKIP_SUFFIXES = {".rrd", ".bpk", ".bin", ".lock"}


def dir_bytes(p: Path) -> int:
    return sum(f.stat().st_size for f in p.rglob("*") if f.is_file())


def unfinished_runs(src: Path):
    """Folders holding a run's config.toml but no summary.json."""
    return [
        c.parent
        for c in src.rglob("config.toml")
        if "checkpoints" not in c.relative_to(src).parts and not (c.parent / "summary.json").exists()
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", type=Path, help="a run tree under runs/out/")
    ap.add_argument("dst", type=Path, help="where it is kept, under runs/checkpoints/")
    ap.add_argument("--max-mb", type=float, default=40.0, help="largest checkpoint kept (MB)")
    a = ap.parse_args()
    if not a.src.is_dir():
        print(f"error: {a.src}: not a folder (expected a run tree under runs/out/)", file=sys.stderr)
        return 2
    copied, size, kept, left_out = 0, 0, [], []
    for f in a.src.rglob("*"):
        rel = f.relative_to(a.src)
        if not f.is_file() or "checkpoints" in rel.parts or f.suffix in SKIP_SUFFIXES:
            continue
        out = a.dst / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, out)
        copied, size = copied + 1, size + f.stat().st_size
    # the destination's checkpoints are replaced by this session's
    for old in list(a.dst.rglob("checkpoints")) if a.dst.exists() else []:
        if old.is_dir():
            shutil.rmtree(old)
    for run in unfinished_runs(a.src):
        for ck in [run / "checkpoints", *run.glob("*/checkpoints")]:
            latest = ck / "latest"
            if not latest.is_file():
                continue
            step = ck / latest.read_text().strip()
            rel = ck.relative_to(a.src)
            if step.is_dir():
                nbytes = dir_bytes(step)
                if nbytes / 1e6 > a.max_mb:
                    left_out.append(f"{rel} ({nbytes / 1e6:.0f} MB > --max-mb {a.max_mb:.0f})")
                    continue
                shutil.copytree(step, a.dst / rel / step.name)
                size += nbytes
            (a.dst / rel).mkdir(parents=True, exist_ok=True)
            shutil.copy2(latest, a.dst / rel / "latest")
            kept.append(str(rel / step.name))
    print(json.dumps({"src": str(a.src), "dst": str(a.dst), "files": copied, "bytes": size,
                      "checkpoints_kept": kept, "checkpoints_left_out": left_out}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
