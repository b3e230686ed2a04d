"""``report.html`` of a sweep: one self-contained page (figures inlined as PNG).

Per mission (a unique label, ``mission_labels``: files that share a name are told apart by their
folder) and sea state: the distributions of the cross-track, heading and speed errors (box
plots), completion and failsafe counts; a heat map of the mean cross-track error over every pair of
swept parameters (``--set`` keys, sea state, seed) that take more than one value; and the worst
runs (failed first, then by cross-track error), each with the ``hil sim`` command that reproduces it.
"""

from __future__ import annotations

import base64
import html
import io
import itertools
import math
from pathlib import Path
from typing import Any

from common.numeric import ordered_sum
from hil.sweep.grid import reproduction

# The path-following error when the summary has it (supervisor.guidance's path metrics), else the
# error against the LOS leg.
CROSS_TRACK = ("tracking.path_cross_track_rms_m", "tracking.cross_track_rms_m")
ERRORS = {"cross-track rms (m)": CROSS_TRACK, "heading error rms (deg)": ("tracking.heading_error_rms_deg",),
          "surge speed error rms (m/s)": ("tracking.surge_speed_error_rms_mps",)}
WORST = 15


def _value(row: dict[str, Any], names: tuple[str, ...]) -> float | None:
    for n in names:
        v = row.get(n)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            return float(v)
    return None


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return f'<img src="data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}">'


def _failed(r: dict[str, Any]) -> bool:
    return r["exit_code"] != 0 or bool(r.get("failsafe_count"))


def mission_labels(rows: list[dict[str, Any]]) -> dict[str, str]:
    """A unique label per mission file (``mission_path``): its name, or, where two files share a name
    (``a/same.plan``, ``b/same.plan``), its folder and name, or failing that its name and content hash."""
    paths: dict[str, tuple[str, str]] = {}  # path -> (name, sha)
    for r in rows:
        paths.setdefault(str(r.get("mission_path") or r["mission"]), (str(r["mission"]), str(r.get("mission_sha") or "")))
    by_name: dict[str, list[str]] = {}
    for mpath, (name, _) in paths.items():
        by_name.setdefault(name, []).append(mpath)
    labels: dict[str, str] = {}
    for name, same in by_name.items():
        if len(same) == 1:
            labels[same[0]] = name
            continue
        folders = {mpath: f"{Path(mpath).parent.name}/{name}" for mpath in same}
        unique = len(set(folders.values())) == len(same)
        for mpath in same:
            labels[mpath] = folders[mpath] if unique else f"{name}-{paths[mpath][1][:8]}"
    return labels


def _label(r: dict[str, Any], labels: dict[str, str]) -> str:
    return labels[str(r.get("mission_path") or r["mission"])]


def write_report(path: Path, rows: list[dict[str, Any]], set_keys: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels_of = mission_labels(rows)
    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((_label(r, labels_of), r["sea_state"]), []).append(r)
    labels = [f"{m}\nSS{s}" for m, s in groups]
    parts = [f"<h1>hil sweep: {len(rows)} runs</h1>",
             f"<p>{sum(not _failed(r) for r in rows)} completed their mission without a failsafe; "
             f"{sum(r['status'] in ('crashed', 'timeout', 'hung') for r in rows)} crashed or timed out.</p>"]

    fig, axes = plt.subplots(len(ERRORS), 1, figsize=(max(6, 1.1 * len(groups) + 2), 3.2 * len(ERRORS)), squeeze=False)
    for ax, (title, names) in zip(axes[:, 0], ERRORS.items()):
        data = [[v for v in (_value(r, names) for r in g) if v is not None] for g in groups.values()]
        ax.boxplot([d or [math.nan] for d in data], showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    parts += ["<h2>Errors per mission and sea state</h2>", _png(fig)]

    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(groups) + 2), 3.2))
    x = list(range(len(groups)))
    done = [sum(r["exit_code"] == 0 for r in g) for g in groups.values()]
    fs = [sum(bool(r.get("failsafe_count")) for r in g) for g in groups.values()]
    err = [sum(r["status"] in ("crashed", "timeout", "hung", "other_code") for r in g) for g in groups.values()]
    ax.bar([i - 0.27 for i in x], done, 0.27, label="completed")
    ax.bar(x, fs, 0.27, label="with a failsafe")
    ax.bar([i + 0.27 for i in x], err, 0.27, label="crashed / timed out")
    ax.set_xticks(x, labels, fontsize=7)
    ax.legend(fontsize=8)
    ax.set_title("runs per mission and sea state", fontsize=9)
    parts += ["<h2>Completion and failsafes</h2>", _png(fig)]

    swept = [c for c in [f"set.{k}" for k in set_keys] + ["sea_state", "seed"]
             if len({r.get(c) for r in rows}) > 1 and all(isinstance(r.get(c), (int, float)) for r in rows)]
    parts.append("<h2>Heat maps: mean cross-track rms over two swept parameters</h2>")
    pairs = list(itertools.combinations(swept, 2))
    if not pairs:
        parts.append("<p>Fewer than two numeric parameters take more than one value in this sweep.</p>")
    for a, b in pairs:
        xs, ys = sorted({r[a] for r in rows}), sorted({r[b] for r in rows})
        grid = [[math.nan] * len(xs) for _ in ys]
        for j, yv in enumerate(ys):
            for i, xv in enumerate(xs):
                vals = [v for r in rows if r[a] == xv and r[b] == yv if (v := _value(r, CROSS_TRACK)) is not None]
                grid[j][i] = ordered_sum(vals) / len(vals) if vals else math.nan
        fig, ax = plt.subplots(figsize=(1.0 * len(xs) + 3, 0.6 * len(ys) + 2))
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=7)
        ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=7)
        ax.set_xlabel(a, fontsize=8)
        ax.set_ylabel(b, fontsize=8)
        fig.colorbar(im, ax=ax, label="m")
        parts.append(_png(fig))

    def badness(r: dict[str, Any]) -> tuple[int, float]:
        return (int(_failed(r)), _value(r, CROSS_TRACK) or 0.0)

    worst = sorted(rows, key=badness, reverse=True)[:WORST]
    cells = "".join(
        f"<tr><td>{html.escape(_label(r, labels_of))}</td><td>{r['sea_state']}</td><td>{r['seed']}</td>"
        f"<td>{html.escape(str(r['status']))}</td><td>{'' if r.get('failsafe_count') is None else r['failsafe_count']}</td>"
        f"<td>{'' if (v := _value(r, CROSS_TRACK)) is None else f'{v:.3f}'}</td>"
        f"<td>{html.escape(str(r.get('error') or ''))}</td><td><code>{html.escape(reproduction(r))}</code></td></tr>"
        for r in worst)
    parts += ["<h2>Worst runs</h2>", "<table><tr><th>mission</th><th>sea state</th><th>seed</th><th>status</th>"
              "<th>failsafes</th><th>cross-track rms (m)</th><th>error</th><th>reproduce</th></tr>" + cells + "</table>"]
    style = ("body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse;font-size:12px}"
             "td,th{border:1px solid #ccc;padding:3px 6px;text-align:left}code{font-size:11px}")
    path.write_text(f"<!doctype html><html><head><meta charset='utf-8'><title>hil sweep</title><style>{style}</style>"
                    f"</head><body>{''.join(parts)}</body></html>\n", encoding="utf-8")
