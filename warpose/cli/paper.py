"""``warpose paper``: Table 2 and Fig. 6 of the paper, every variant on both synthetic skeletons."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..jobs import default_batch_size
from ..paper import PAPER_BUDGET, PAPER_IMAGES, PAPER_SKELETONS, run_paper
from ..search.config import VARIANTS, SearchConfig
from .common import DEFAULTS, EXIT_OK, Reporter, add_common, budget_arg, json_text, positive_int, resolve_device_arg, seed_arg

NAME = "paper"


def add_parser(sub, fmt) -> argparse.ArgumentParser:
    pa = sub.add_parser(NAME, help="reproduce Table 2 and Fig. 6 (all variants, both skeletons)", formatter_class=fmt)
    pa.add_argument("--out", type=Path, default=Path("warpose-paper"), help="output folder (resumable)")
    pa.add_argument("--budget", type=budget_arg, default=PAPER_BUDGET, help="fitness evaluations per image")
    pa.add_argument("--images", type=positive_int(1), default=PAPER_IMAGES, help="images per skeleton")
    pa.add_argument("--skeletons", default=",".join(PAPER_SKELETONS), help="comma-separated skeletons")
    pa.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated variants")
    pa.add_argument("--population", type=positive_int(2), default=DEFAULTS.population, help="population size")
    pa.add_argument("--seed", type=seed_arg, default=DEFAULTS.seed, help="random seed, 0..2**32-1 (image i uses random stream i)")
    pa.add_argument("--faithful", action="store_true", help="the paper's own algorithm (Algorithm 1 and Section 4.2: "
                    "iterations of about 1e5 evaluations, predictors evolved every iteration, trainers every 100, no "
                    "elite, no polish) instead of warpose's default search")
    pa.add_argument("--batch-size", type=positive_int(1), default=None, help="images searched at once (default: 16 on "
                    "CUDA, 1 on CPU; results do not depend on it)")
    pa.add_argument("--dense", action="store_true", help="render at 1280 x 960 over the same field of view: clouds of "
                    "about 40,000 points, the paper's density (default: 640 x 480, 8,000-14,000 points)")
    add_common(pa, search=False)
    return pa


def run(args, rep: Reporter) -> int:
    dev = resolve_device_arg(args.device, rep)
    skels = tuple(s.strip() for s in args.skeletons.split(",") if s.strip())
    variants = tuple(v.strip() for v in args.variants.split(",") if v.strip())
    cfg = SearchConfig.faithful() if args.faithful else SearchConfig()
    batch = args.batch_size or default_batch_size(dev)
    out = run_paper(args.out, budget=args.budget, n_images=args.images, skeletons=skels, variants=variants,
                    device=str(dev), seed=args.seed, population=args.population, config=cfg, batch_size=batch,
                    intrinsics="paper-dense" if args.dense else "paper",
                    progress=lambda done, total, label: rep.bar(f"paper {label}", done, total, force=True))
    rep.end_bar()
    if args.json:
        print(json_text(json.loads(json.dumps(out, default=str))))
    else:
        rep.out(f"Table 2: {args.out / 'table2.md'}; Fig. 6: {args.out / 'fig6.png'}")
    return EXIT_OK
