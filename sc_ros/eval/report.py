"""Present a ``KittiEvalResult``: the devkit-style text table, the JSON file and PR-curve PNGs."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from sc_ros.eval.kitti import DIFFICULTIES, RECALLS, KittiEvalResult

# Row labels as the Python port prints them (padded to one width), stereo rows added.
_ROW = {"bbox": "bbox", "bev": "bev", "3d": "3d", "aos": "aos", "stereo_left": "stereo_left",
        "stereo_right": "stereo_right", "stereo": "stereo"}


def to_json(result: KittiEvalResult) -> dict:
    """``json[overlap_set][class][metric][recall][difficulty]`` = AP in percent."""
    return {s: {c: {m: {r: {d: float(result.ap[s][c][m][r][d]) for d in DIFFICULTIES} for r in RECALLS}
                    for m in result.metrics} for c in result.classes} for s in result.ap}


def write_json(path: str | os.PathLike, result: KittiEvalResult) -> Path:
    """Write ``to_json(result)`` atomically (temp file in the same folder + ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(to_json(result), fh, indent=2)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def format_table(result: KittiEvalResult) -> str:
    """The table as the devkit's Python port prints it: per class and overlap set a header
    ``Car AP@0.70, 0.70, 0.70:`` (minimum overlaps of bbox, bev, 3d), then one line per metric
    with Easy, Moderate, Hard; first the R11 block, then R40."""
    width = max(len(_ROW[m]) for m in result.metrics)
    lines = [f"KITTI evaluation of {result.n_images} images"]
    if not result.aos_computed:
        lines.append("(AOS not computed: some detection has alpha = -10, as in the devkit)")
    for rec in RECALLS:
        tag = "AP_R11" if rec == "R11" else "AP_R40"
        lines.append("")
        lines.append(f"----------- {tag} -----------")
        for cls in result.classes:
            for sname in result.ap:
                mo = [result.min_overlap(sname, cls, m) for m in ("bbox", "bev", "3d")]
                lines.append(f"{cls} {tag}@{mo[0]:.2f}, {mo[1]:.2f}, {mo[2]:.2f} ({sname}):")
                for m in result.metrics:
                    vals = result.ap[sname][cls][m][rec]
                    lines.append(f"{_ROW[m]:<{width}} AP:" + ", ".join(f"{vals[d]:.4f}" for d in DIFFICULTIES))
    return "\n".join(lines) + "\n"


def save_pr_plots(result: KittiEvalResult, out_dir: str | os.PathLike) -> list[Path]:
    """One PNG per overlap set, class and metric: precision (AOS for ``aos``) against the
    devkit's recall sample points ``i / 40`` for Easy, Moderate and Hard, as the devkit plots
    them. Files ``<set>_<class>_<metric>.png``; each written atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    xs = [i / 40.0 for i in range(41)]
    for sname, per_class in result.curves.items():
        for cls, per_metric in per_class.items():
            for metric, per_diff in per_metric.items():
                fig = Figure(figsize=(5, 4), dpi=100)
                FigureCanvasAgg(fig)
                ax = fig.add_subplot(1, 1, 1)
                for diff in DIFFICULTIES:
                    cv = per_diff[diff]
                    ax.plot(xs, cv.precision, label=f"{diff} (R40 {cv.ap_r40:.2f})")
                mo = result.min_overlap(sname, cls, metric)
                ax.set_title(f"{cls} {metric} @ {mo:.2f} ({sname})")
                ax.set_xlabel("recall")
                ax.set_ylabel("orientation similarity" if metric == "aos" else "precision")
                ax.set_xlim(0, 1)
                ax.set_ylim(0, 1.02)
                ax.grid(True, alpha=0.3)
                ax.legend(loc="lower left", fontsize=8)
                path = out / f"{sname}_{cls.lower()}_{metric}.png"
                fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=out)
                os.close(fd)
                try:
                    fig.savefig(tmp, format="png")
                    os.replace(tmp, path)
                except BaseException:
                    if os.path.exists(tmp):
                        os.unlink(tmp)
                    raise
                written.append(path)
    return written
