"""`phypush-data merge`: combine datasets from several labs."""
from __future__ import annotations

from pathlib import Path

from phypush_cli.common import add_command, print_json

EXAMPLES = """
  phypush-data merge lab_a/ lab_b/ --out pooled/
  phypush-data merge lab_a/ lab_b/ --out pooled/ --config splits.toml   # one split rule for the union
  phypush-data merge pooled/ lab_c/ --out pooled/ --json                 # merge into an existing one
"""


def register(subparsers) -> None:
    p = add_command(subparsers, "merge", help="merge datasets (same format MAJOR version)",
                    description="Combine datasets whose format MAJOR versions and window settings match. Each "
                                "push keeps its provenance (origin dataset id, lab, robot); a push present in "
                                "several inputs is kept once; domains and splits are re-derived over the union "
                                "without leakage; stats, manifest and card are rewritten.",
                    examples=EXAMPLES)
    p.add_argument("inputs", nargs="+", type=Path, metavar="DATASET")
    p.add_argument("--out", required=True, type=Path, metavar="DATASET")
    p.add_argument("--config", type=Path, metavar="FILE", help="split rules (TOML or JSON; [splits] section)")
    p.add_argument("--seed", type=int, help="split seed (overrides the rules)")
    p.add_argument("--name", help="dataset name (default: the folder name)")
    p.add_argument("--license", metavar="SPDX", help="licence of the merged dataset (default: the inputs' if they "
                   "agree; inputs with different licences are refused without it)")
    p.add_argument("--creator", metavar="NAME",
                   help="creator of the merged dataset (default: the inputs' if they agree)")
    p.add_argument("--citation", metavar="TEXT",
                   help="citation of the merged dataset (default: the inputs' if they agree)")
    p.add_argument("--json", action="store_true", help="print one JSON report")
    p.set_defaults(func=run)


def run(args) -> int:
    from dataclasses import replace

    from phypush_data.dataset import SplitRules, merge
    from phypush_data.dataset.format import read_info

    rules = None
    if args.config is not None:
        from phypush_data.convert.splits import load_config_file

        sections = load_config_file(args.config)
        rules = SplitRules.from_dict(sections.get("splits", {}))
    if args.seed is not None:
        # a shared dataset may lack (or garble) its split rules: fall back to the defaults, not a KeyError
        stored = read_info(args.inputs[0]).get("splits")
        rules = replace(rules or SplitRules.from_dict(stored if isinstance(stored, dict) else {}, stored=True),
                        seed=args.seed)
    report = merge(args.inputs, args.out, rules=rules, name=args.name, license=args.license, creator=args.creator,
                   citation=args.citation)
    if args.json:
        print_json(report.to_dict())
        return 0
    c = report.counts
    print(f"{report.out}: merged {len(report.inputs)} dataset(s) → {c['episodes']} pushes, {c['windows']} windows "
          f"({report.duplicates_dropped} duplicate push(es) dropped); content id {report.content_id}")
    for entry in report.inputs:
        print(f"  from {entry['content_id']} ({entry['name'] or 'unnamed'}, format {entry['format_version']}, "
              f"licence {entry['license']}): {entry['episodes']} pushes")
    for split, per in c.get("windows_by_split_domain", {}).items():
        print(f"  {split:5s} " + ", ".join(f"{d} {n}" for d, n in per.items()))
    return 0
