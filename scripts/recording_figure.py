"""Draw a recording's views with matplotlib, from the data in the .rrd file.

For docs and for machines without a Rerun viewer: reads the recording back
with ``icarl.recording.read_entity`` (``rerun.chunk.RrdReader``) and draws the
four views of the stored layout for one trial: the world (outlines every 20
steps, trailer path, goal and success circle), the input space (response
map, partition boundaries and weights, the trial's input trajectory), the
per-trial scalars, and the readings against ground truth.

    python scripts/recording_figure.py RUN.rrd OUT.png [--trial K]

``--trial`` defaults to the last trial with a world view.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import NoReturn

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from icarl.recording import RESPONSE_PIXELS, entity_paths, read_entity  # noqa: E402


def _rgb(packed: int) -> tuple[float, float, float]:
    return tuple(((packed >> shift) & 0xFF) / 255 for shift in (24, 16, 8))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rrd", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--trial", type=int)
    ns = parser.parse_args()
    rrd = ns.rrd

    def fail(problem: str) -> NoReturn:
        # one line and status 2, as the icarl commands report bad input
        parser.exit(2, f"{parser.prog}: error: {problem}\n")

    if not rrd.is_file():
        fail(f"{rrd} does not exist" if not rrd.exists() else f"{rrd} is not a file")
    if not ns.out.parent.is_dir():
        fail(f"cannot write {ns.out}: folder {ns.out.parent} does not exist")
    try:  # (a file cut short has no footer: the readers read it without rerun's warning, or fail below)
        paths = entity_paths(rrd)
        trucks = read_entity(rrd, "/world/rig/truck")
        # each trial's last chunk: a file cut off inside a trial (a killed run) holds its world view only
        ended = {r["trial"] for r in read_entity(rrd, "/input/response")}
    except (RuntimeError, ValueError, OSError) as err:  # rerun's exceptions for a file it cannot decode
        detail = (str(err).splitlines() or [type(err).__name__])[0].replace(f"Failed to read RRD file at {rrd}: ", "")
        fail(f"cannot read {rrd} as a Rerun recording: {detail}")
    filmed = sorted({r["trial"] for r in trucks} & ended)
    if not filmed:
        fail(f"{rrd} holds no whole trial with a world view (/world/rig/truck): not an icarl train recording, "
             "one of a serial rig, or one cut off in its first trial")
    trial = ns.trial if ns.trial is not None else filmed[-1]
    if trial not in filmed:
        gaps = len(filmed) < filmed[-1] - filmed[0] + 1  # recorded with --record-every N
        fail(f"--trial {trial} is not in {rrd}: it holds the world view of {len(filmed)} trials from {filmed[0]} "
             f"to {filmed[-1]}{' (not every one)' if gaps else ''}")
    rows = [r for r in trucks if r["trial"] == trial]
    trailers = [r for r in read_entity(rrd, "/world/rig/trailer") if r["trial"] == trial]
    path = [r for r in read_entity(rrd, "/world/rig/trailer_path") if r["trial"] == trial][-1]
    goal = [r for r in read_entity(rrd, "/world/goal/radius") if r["trial"] == trial][-1]

    fig = plt.figure(figsize=(13, 8.5), layout="constrained")
    grid = fig.add_gridspec(2, 2, height_ratios=[3, 2])
    fig.suptitle(f"{rrd.name}: trial {trial} (steps {rows[0]['step']}-{rows[-1]['step']} of the run)")

    ax = fig.add_subplot(grid[0, 0])
    ax.set_title("World (top-down, inches)")
    for i, (truck, trailer) in enumerate(zip(rows, trailers)):
        if i % 20 and i != len(rows) - 1:
            continue
        alpha = 0.25 + 0.75 * (i == len(rows) - 1)
        ax.plot(*np.array(truck["LineStrips2D:strips"][0]).T, color="tab:blue", alpha=alpha, lw=1)
        ax.plot(*np.array(trailer["LineStrips2D:strips"][0]).T, color="tab:blue", alpha=alpha, lw=1)
    ax.plot(*np.array(path["LineStrips2D:strips"][0]).T, color="0.3", lw=1, label="trailer path")
    ax.plot(*np.array(goal["LineStrips2D:strips"][0]).T, color="tab:green", lw=1.5, label="goal radius")
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=8)

    ax = fig.add_subplot(grid[0, 1])
    ax.set_title("Input space (hitch x goal, degrees) after the trial")
    bounds = np.array(read_entity(rrd, "/input/bounds", static=True)[0]["LineStrips2D:strips"][0])
    hb, gb = bounds[:, 0].max(), bounds[:, 1].max()
    response = [r for r in read_entity(rrd, "/input/response") if r["trial"] == trial][-1]
    image = np.array(response["Image:buffer"][0], dtype=np.uint8).reshape(RESPONSE_PIXELS, RESPONSE_PIXELS, 3)
    ax.imshow(image, extent=(-hb, hb, -gb, gb), aspect="auto")
    for name in ("hitch_boundaries", "goal_boundaries", "lattice_edges"):
        entity = f"/input/partition/{name}"
        if entity not in paths:
            continue
        row = [r for r in read_entity(rrd, entity) if r["trial"] == trial][-1]
        colours = row.get("LineStrips2D:colors") or [0x5A5A5AFF]
        for i, strip in enumerate(row["LineStrips2D:strips"]):
            ax.plot(*np.array(strip).T, color=_rgb(colours[min(i, len(colours) - 1)]), lw=1)
    for name in ("hitch_weights", "goal_weights", "lattice_points"):
        entity = f"/input/partition/{name}"
        if entity in paths:
            row = [r for r in read_entity(rrd, entity) if r["trial"] == trial][-1]
            ax.plot(*np.array(row["Points2D:positions"]).T, "k.", ms=6)
    trajectory = [r for r in read_entity(rrd, "/input/trajectory") if r["trial"] == trial][-1]
    for strip in trajectory["LineStrips2D:strips"]:
        ax.plot(*np.array(strip).T, color="k", lw=1.5)
    ax.set_xlim(-hb, hb)
    ax.set_ylim(-gb, gb)
    ax.set_xlabel("hitch angle (deg)")
    ax.set_ylabel("goal angle (deg)")

    ax = fig.add_subplot(grid[1, 0])
    ax.set_title("Per trial")
    series = {name: read_entity(rrd, f"/scalars/{name}") for name in
              ("success", "success_rate", "trial_length", "eligibility_sum")}
    trials = [r["trial"] for r in series["success"]]
    ax.plot(trials, [r["Scalars:scalars"][0] for r in series["success"]], ".", ms=3, label="success (0/1)")
    ax.plot(trials, [r["Scalars:scalars"][0] for r in series["success_rate"]], label="rolling success rate")
    ax.set_xlabel("trial")
    ax.set_ylim(-0.05, 1.05)
    twin = ax.twinx()
    twin.plot(trials, [r["Scalars:scalars"][0] for r in series["trial_length"]], color="tab:gray", lw=0.8,
              label="trial length")
    twin.plot(trials, [r["Scalars:scalars"][0] for r in series["eligibility_sum"]], color="tab:purple", lw=0.8,
              label="sum of eligibilities")
    ax.axvline(trial, color="k", lw=0.5, ls=":")
    ax.legend(loc="upper left", fontsize=8)
    twin.legend(loc="upper right", fontsize=8)

    ax = fig.add_subplot(grid[1, 1])
    ax.set_title("Readings and ground truth (degrees)")
    for name, colour in (("hitch", "tab:blue"), ("goal", "tab:orange")):
        values = [r for r in read_entity(rrd, f"/angles/rig/{name}") if r["trial"] == trial]
        t = [r["sim_time"] for r in values]
        both = np.array([r["Scalars:scalars"] for r in values])
        ax.plot(t, both[:, 0], color=colour, label=f"{name} reading")
        ax.plot(t, both[:, 1], color="k", ls="--", lw=0.8, label=f"{name} truth")
    ax.set_xlabel("sim_time (s)")
    ax.legend(fontsize=8)
    try:
        fig.savefig(ns.out, dpi=90)
    except OSError as err:
        fail(f"cannot write {ns.out}: {err.strerror or err}")
    print(f"wrote {ns.out}")


if __name__ == "__main__":
    main()
