#!/usr/bin/env python3
"""One A/B line per bench report and class: the defaults row of each `unblock bench` JSON given,
against the issue-26 targets (speed 0.9-1.1x real, Jitter and FootSkate <= 1.2x real, KE <= 8 cm)
and the paired comparisons with no-tolerance and the spline. Reads only what the bench wrote.

    python3 bench/val/summarize.py bench/val/*.json > bench/val/summary.md
"""
import json
import sys

def defaults_label(report):
    """The row the comparisons are made on (`unblock detail`'s defaults), else the first row."""
    compared = report.get("comparisons") or []
    return compared[0]["ours"] if compared else report["rows"][0]["method"]


def cells(rows, reference, verdicts, label):
    row = next((r for r in rows if r["method"] == label), None)
    if row is None:
        return None
    jitter = row["jitter"] / reference["jitter"]
    skate = row["footskate"] / reference["footskate"]
    return [
        f"{row['joint_speed_ratio']:.2f}",
        f"{jitter:.2f}",
        f"{skate:.2f}",
        f"{100 * row['ke']:.1f}",
        f"{row['pose_speed_fd']:.3g}",
        f"{row['fid']:.3g}",
        verdicts,
    ]


def verdicts_of(report, group):
    out = []
    for c in report.get("comparisons", []):
        if c["group"] == group:
            other = "no-tol" if c["other"] == "no-tolerance" else c["other"]
            word = "wins" if c["hi"] < 0 else ("loses" if c["lo"] > 0 else "tie")
            out.append(f"{c['distance']} vs {other}: {word}")
    return "; ".join(out)


def main(paths):
    print("| run | clips | speed ÷ real | Jitter ÷ real | FootSkate ÷ real | KE cm | PS-FD | FID | against no-tolerance and the spline |")
    print("|---|---|---|---|---|---|---|---|---|")
    for path in paths:
        report = json.load(open(path))
        name = path.rsplit("/", 1)[-1].removesuffix(".json")
        sets = [(f"all ({report['clips']})", None, report["rows"], report["reference"])]
        sets += [(f"{g['group']} ({g['clips']})", g["group"], g["rows"], g["reference"]) for g in report["groups"]]
        for label, group, rows, reference in sets:
            c = cells(rows, reference, verdicts_of(report, group), defaults_label(report))
            if c:
                print(f"| {name} | {label} | " + " | ".join(c) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
