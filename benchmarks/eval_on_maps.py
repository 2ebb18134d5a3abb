"""A trained policy against the scripted one on another scenario than it was trained on (e.g.
generated maps it never saw), paired by seed exactly as ``mlccst eval`` does.

    python benchmarks/eval_on_maps.py models/ppo_mlccst_n8 --scenario random \\
        --out runs/eval_random

``mlccst eval`` evaluates on the scenario stored in the model's ``train_summary.json``. This
script copies the model (``final_model.zip`` and ``train_summary.json``) into ``OUT/model/``
with that scenario replaced, then runs :func:`mlccst_env.training.evaluate` on the copy
(test seeds 2000-2039, the training horizon and 1,500 steps, the training shield and env
options). With ``--scenario random`` test seed S is the generated map ``random:S`` and its
start. Writes the evaluation's files into ``OUT/`` (``comparison.md`` is the table).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", help="a trained run directory (train_summary.json beside it)")
    ap.add_argument("--scenario", default="random")
    ap.add_argument("--out", default="runs/eval_random")
    ap.add_argument("--overwrite", action="store_true")
    args = ap.parse_args(argv)
    from mlccst_env.training.evaluate import evaluate, format_table
    from mlccst_env.training.policy import model_file

    src, out = Path(args.model), Path(args.out)
    copy = out.parent / f".{out.name}_model"
    copy.mkdir(parents=True, exist_ok=True)
    shutil.copy2(model_file(src), copy / "final_model.zip")
    summary = json.loads((src / "train_summary.json").read_text())
    summary["config"]["scenario"] = args.scenario
    (copy / "train_summary.json").write_text(json.dumps(summary, indent=1))
    res = evaluate(copy, out_dir=out, overwrite=args.overwrite)
    print(format_table(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
