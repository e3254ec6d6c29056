#!/usr/bin/env python3
"""Prints the paper's Table I layout from `flatvpr --json evaluate` rows.

usage: print_table.py EVALUATE.jsonl MAPS.json
"""
import json
import sys


def mean(values):
    values = list(values)
    return sum(values) / len(values) if values else 0.0


def main():
    evaluations = [json.loads(line) for line in open(sys.argv[1]) if line.strip()]
    maps = json.load(open(sys.argv[2]))
    maps = maps.get("maps", maps) if isinstance(maps, dict) else maps
    head = "{:<14} | {:>6} {:>6} {:>6} {:>6} | {:>6} {:>6} {:>6} {:>6} | {:>7} | {}"
    # How the maps rank and what their anchors hold (BuildMap's defaults:
    # cosine for unit-norm descriptors, fitted anchor values); the baseline
    # uses the same metric and anchor values on the raw descriptors.
    metrics = sorted({m.get("parameters", {}).get("metric", "METRIC_L2") for m in maps})
    values = sorted({m.get("parameters", {}).get("anchors", {}).get("values", "")
                     for m in maps})
    print("\nTable I through the map service (EvaluateMap); tau = 25 m; R@k in %")
    print("metric: {}; anchor values: {}\n".format(
        ", ".join(x.replace("METRIC_", "").lower() for x in metrics),
        ", ".join(x.replace("ANCHOR_VALUES_", "").lower() or "sampled" for x in values)))
    print(head.format("", "Base", "", "", "", "FlatVPR", "", "", "", "", ""))
    print(head.format("DB season", "MRR", "R@1", "R@5", "R@10", "MRR", "R@1", "R@5", "R@10",
                      "dMRR", "wins"))
    print("-" * 100)
    row_fmt = "{:<14} | {:6.3f} {:6.1f} {:6.1f} {:6.1f} | {:6.3f} {:6.1f} {:6.1f} {:6.1f} | {:+7.3f} | {}/{}"
    all_rows = []

    def print_row(name, rows):
        b = [r["baseline"] for r in rows]
        f = [r["flatvpr"] for r in rows]
        wins = sum(1 for r in rows if r["flatvpr"]["mrr"] > r["baseline"]["mrr"])
        print(row_fmt.format(
            name, mean(m["mrr"] for m in b), 100 * mean(m["recall_at_1"] for m in b),
            100 * mean(m["recall_at_5"] for m in b), 100 * mean(m["recall_at_10"] for m in b),
            mean(m["mrr"] for m in f), 100 * mean(m["recall_at_1"] for m in f),
            100 * mean(m["recall_at_5"] for m in f), 100 * mean(m["recall_at_10"] for m in f),
            mean(m["mrr"] for m in f) - mean(m["mrr"] for m in b), wins, len(rows)))

    for e in evaluations:
        print_row(e["db_session_name"], e["rows"])
        all_rows.extend(e["rows"])
    print("-" * 100)
    print_row("Average", all_rows)
    wins = sum(1 for r in all_rows if r["flatvpr"]["mrr"] > r["baseline"]["mrr"])
    print("\nWin rate: {}/{} pairs = {:.1f}%".format(
        wins, len(all_rows), 100.0 * wins / max(1, len(all_rows))))
    sparse = sum(int(m["storage_bytes"]) for m in maps)
    dense = sum(int(m["metrics"]["dense_bytes"]) for m in maps)
    print("Storage: {} maps, {} B sparse vs {} B dense = {:.2f}% (shared adapter not included)"
          .format(len(maps), sparse, dense, 100.0 * sparse / max(1, dense)))


if __name__ == "__main__":
    main()
