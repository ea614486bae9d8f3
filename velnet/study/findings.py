"""What the study found, in words: one sentence a finding, every number read from a committed report's table.

Each finding reads the CSV tables that `velnet report` wrote (this study's, or a sibling report folder's: the
128 px ladder, exp9-exp12), formats each number it quotes through `Cite`, and records where the number came from
(table, row, column), so that a test can check every number in the text against its table. A finding whose table
is absent is left out and named as such; one whose control is missed or not judged says so in its sentence.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd


@dataclass(frozen=True)
class Source:
    """Where a quoted number lives: a table (relative to the reports folder), the row's keys, the column."""

    table: str
    row: tuple[tuple[str, object], ...]
    column: str
    digits: int


@dataclass
class Finding:
    """One sentence with its link, and each quoted number's text and source."""

    title: str
    text: str
    link: str
    numbers: list[tuple[str, Source]] = field(default_factory=list)


def fmt(x: float, digits: int = 2) -> str:
    """A quoted number: `digits` decimals (a minus sign as '−' is not used, so the text greps as the table)."""
    return f"{float(x):.{digits}f}"


class Cite:
    """Reads rows of the tables under one reports folder and formats the numbers a sentence quotes from them."""

    def __init__(self, reports_dir: Path):
        """A citer of the tables under reports_dir."""
        self.root = reports_dir
        self.numbers: list[tuple[str, Source]] = []

    def table(self, *candidates: str) -> tuple[str, pd.DataFrame] | None:
        """The first of the candidate tables (paths relative to the reports folder) that exists, read."""
        for rel in candidates:
            if (self.root / rel).is_file():
                return rel, pd.read_csv(self.root / rel)
        return None

    def row(self, found: tuple[str, pd.DataFrame], **keys) -> dict | None:
        """The one row of a table whose columns equal keys (None where none or several match)."""
        rel, df = found
        m = pd.Series(True, index=df.index)
        for k, v in keys.items():
            if k not in df.columns:
                return None
            col = pd.to_numeric(df[k], errors="coerce")
            if isinstance(v, (int, float)) and col.notna().all():
                m &= col == float(v)
            else:
                m &= df[k].astype(str) == str(v)
        if m.sum() != 1:
            return None
        return {"_table": rel, "_keys": tuple(keys.items()), **df[m].iloc[0].to_dict()}

    def n(self, row: dict, column: str, digits: int = 2) -> str:
        """Quote row[column], formatted, and record where it came from."""
        text = fmt(row[column], digits)
        self.numbers.append((text, Source(row["_table"], row["_keys"], column, digits)))
        return text

    def ci(self, row: dict, value: str, lo: str, hi: str, digits: int = 2, unit: str = "") -> str:
        """'value[unit] (lo to hi)' of a row, each quoted: the value and its 95 % interval."""
        return f"{self.n(row, value, digits)}{unit} ({self.n(row, lo, digits)} to {self.n(row, hi, digits)})"

    def units(self, row: dict, seqs: str = "n_test_sequences", seeds: str = "n_seeds") -> str:
        """'S test sequences x K seeds' of a row (the independent units behind its interval)."""
        s = int(row[seqs]) if seqs in row and pd.notna(row[seqs]) else None
        k = int(row[seeds]) if seeds in row and pd.notna(row[seeds]) else None
        parts = [f"{s} test sequences" if s is not None else None, f"{k} seeds" if k else None]
        return " x ".join(p for p in parts if p) or "units not recorded"


def revision(reports_dir: Path, folder: str) -> str:
    """The git revision a report folder's README names ('?' where none)."""
    readme = reports_dir / folder / "README.md"
    m = re.search(r"git revision `([^`]+)`", readme.read_text()) if readme.is_file() else None
    return m.group(1) if m else "?"


def _control(c: Cite, folder: str, needle: str) -> str:
    """' The control (...) is met/missed/not judged.' from a report folder's controls.csv row naming `needle`."""
    found = c.table(f"{folder}/controls.csv" if folder else "controls.csv")
    if found is None:
        return " Its control is not in the reports."
    rel, df = found
    hits = df[df.control.astype(str).str.contains(needle, regex=False)]
    if len(hits) != 1:
        return " Its control is not in the reports."
    r = c.row(found, control=hits.control.iloc[0])
    verdict = ("not judged (too few units)" if str(r["judged"]) != "True"
               else "met" if str(r["met"]) == "True" else "missed")
    return (f" Its control ({r['control']}: {r['measure']} {c.ci(r, 'value', 'lo', 'hi')}, target {r['target']}) "
            f"is {verdict}.")


def _blur_or_context(c: Cite) -> Finding | None:
    t = c.table("exp7/blur_swap.csv")
    if t is None:
        return None
    r0, r1 = c.row(t, context_coupling=0), c.row(t, context_coupling=1)
    if r0 is None or r1 is None:
        return None
    scene_read = r1["scene_lo"] > r1["blur_hi"]
    blur_read = r0["blur_lo"] > r0["scene_hi"]
    text = ("Where the scene predicts the speed (coupling 1), the network reads "
            + ("the scene, not the blur" if scene_read else "both the scene and the blur")
            + f": when the blur is swapped for another speed's, its prediction follows the scene with slope "
            f"{c.ci(r1, 'scene_slope', 'scene_lo', 'scene_hi')} and the blur with "
            f"{c.ci(r1, 'blur_slope', 'blur_lo', 'blur_hi')}. Where it does not (coupling 0), it reads "
            + ("the blur" if blur_read else "neither apart") + ": "
            f"{c.ci(r0, 'blur_slope', 'blur_lo', 'blur_hi')} against "
            f"{c.ci(r0, 'scene_slope', 'scene_lo', 'scene_hi')} ({c.units(r1)}).")
    return Finding("Blur or context (exp7)", text + _control(c, "", "no blur, no context"), "exp7/README.md")


def _onset(c: Cite) -> Finding | None:
    t = c.table("exp6/blur_strength.csv")
    if t is None:
        return None
    rel, df = t
    df = df[df.domain.astype(str) != "sharp_c0"].sort_values("exposure_ms")
    read = df[df.ratio_hi < 1.0]
    if read.empty:
        best = c.row(t, domain=df.sort_values("ratio_hi").domain.iloc[0])
        return Finding("Readability onset (exp6)", "No rung of the blur-alone ladder is read: every MAE / mean "
                       f"ratio's interval reaches 1, the best's ({c.n(best, 'median_blur_px_max', 1)} px) "
                       f"{c.ci(best, 'mae_over_baseline', 'ratio_lo', 'ratio_hi', 4)} ({c.units(best, 'n_sequences')})."
                       + _control(c, "", "blur alone (blurred_c0)"), "exp6/README.md")
    first = c.row(t, domain=read.domain.iloc[0])
    below = df[df.exposure_ms < first["exposure_ms"]]
    text = (f"Blur alone becomes readable at {c.n(first, 'median_blur_px_max', 1)} px of median blur "
            f"({c.n(first, 'exposure_ms', 1)} ms): MAE / mean baseline "
            f"{c.ci(first, 'mae_over_baseline', 'ratio_lo', 'ratio_hi', 4)}"
            f" ({c.units(first, 'n_sequences')}), the first rung whose whole interval lies below 1")
    if not below.empty:
        b = c.row(t, domain=below.domain.iloc[-1])
        text += (f"; at {c.n(b, 'median_blur_px_max', 1)} px it is "
                 f"{c.ci(b, 'mae_over_baseline', 'ratio_lo', 'ratio_hi', 4)}, no better than the mean")
    return Finding("Readability onset (exp6)", text + "." + _control(c, "", "blur alone (blurred_c0)"),
                   "exp6/README.md")


def _camera(c: Cite) -> Finding | None:
    t1 = c.table("exp9_camera/exp9/table1_gradient.csv", "exp9/table1_gradient.csv")
    t2 = c.table("exp9_camera/exp9/table2_camera.csv", "exp9/table2_camera.csv")
    if t1 is None or t2 is None:
        return None
    folder = t1[0].rsplit("/", 2)[0] if t1[0].count("/") > 1 else "exp9"
    motion, camera = c.row(t1, test_set="kitti_clean"), c.row(t1, test_set="kitti_still")
    clean = c.row(t2, model="velocity_kitti_camera", test_set="kitti_clean")
    to_cam = c.row(t2, model="velocity_vkitti_like", test_set="kitti")
    still = c.row(t2, model="velocity_kitti_camera", test_set="kitti_still")
    if None in (motion, camera, clean, to_cam, still):
        return None
    camera_made = camera["lo"] > 1.0 and motion["lo"] <= 1.0 <= motion["hi"]
    text = (("The seed study's Table 1 gap between clean and camera frames is the camera's, not the motion's: the "
             if camera_made else "The seed study's Table 1 gap is not the camera's alone: the ") +
            f"gradient metric's clean / frame ratio is {c.ci(camera, 'clean_over_cell', 'lo', 'hi', 3)} for the camera "
            f"with no motion and {c.ci(motion, 'clean_over_cell', 'lo', 'hi', 3)} for the motion without the camera "
            f"({int(camera['n_sequences'])} test sequences). In Table 2 a model trained on the KITTI-like camera errs "
            f"{c.ci(clean, 'over_in_domain', 'lo', 'hi', unit='x')} its own error on clean renders and a clean model "
            f"{c.ci(to_cam, 'over_in_domain', 'lo', 'hi', unit='x')} on camera frames, while taking the motion out of "
            f"the camera frames changes the camera model's error {c.ci(still, 'over_in_domain', 'lo', 'hi', 3, 'x')} "
            f"({c.units(clean)})" + (": the collapse is the camera stage's, not the blur's." if
                                    clean["lo"] > 1 and to_cam["lo"] > 1 and still["lo"] <= 1 <= still["hi"] else "."))
    return Finding("The camera, not the blur (exp9)", text, f"{folder}/README.md")


def _exposure_input(c: Cite) -> Finding | None:
    t = c.table("exp9_exposure/exp9_exposure/exposure_input.csv", "exp9_exposure/exposure_input.csv")
    if t is None:
        return None
    rel, df = t
    without = df[(df.exposure_input.astype(str) == "False") & ~df.test_set.astype(str).str.endswith("_still")]
    given = df[(df.exposure_input.astype(str) == "True") & ~df.test_set.astype(str).str.endswith("_still")]
    still = df[df.test_set.astype(str).str.endswith("_still")]
    if len(without) != 1 or len(given) != 1 or len(still) != 1:
        return None
    a, b, s = (c.row(t, model=x.model.iloc[0]) for x in (without, given, still))
    text = (f"Given each frame's exposure time, a model under auto exposure reads speed at "
            f"{c.ci(b, 'mae_over_baseline', 'ratio_lo', 'ratio_hi')} of the mean baseline's MAE, against "
            f"{c.ci(a, 'mae_over_baseline', 'ratio_lo', 'ratio_hi')} without it; the same model on still frames "
            f"stays at {c.ci(s, 'mae_over_baseline', 'ratio_lo', 'ratio_hi')} ({c.units(b)})"
            + (": the exposure helps only through the blur it scales." if s["ratio_lo"] >= 0.9 else "."))
    return Finding("The exposure as an input (exp9_exposure)", text, f"{rel.rsplit('/', 2)[0]}/README.md")


def _bound(c: Cite) -> Finding | None:
    t = c.table("exp11_bound_128/exp11/per_domain.csv", "exp11_bound/exp11/per_domain.csv", "exp11/per_domain.csv")
    if t is None:
        return None
    rel, df = t
    df = df.sort_values("median_blur_px_max")
    lo, hi = c.row(t, domain=df.domain.iloc[0]), c.row(t, domain=df.domain.iloc[-1])
    text = (f"The CNN's RMSE is {c.ci(lo, 'cnn_over_crb', 'cnn_lo', 'cnn_hi', 1, 'x')} the Cramér–Rao bound of its "
            f"frames at {c.n(lo, 'median_blur_px_max', 1)} px of median blur and "
            f"{c.ci(hi, 'cnn_over_crb', 'cnn_lo', 'cnn_hi', 1, 'x')} at {c.n(hi, 'median_blur_px_max', 1)} px "
            f"({int(hi['n_sequences'])} test sequences), while a maximum-likelihood reader that knows the scene "
            f"reaches {c.ci(hi, 'oracle_ml_over_crb', 'oracle_ml_lo', 'oracle_ml_hi', unit='x')} "
            f"({int(hi['oracle_ml_n'])} frames)" + ("; the gap grows with the blur." if hi["cnn_lo"] > lo["cnn_hi"]
                                                   else "."))
    return Finding("The CNN against the frame's bound (exp11)", text, f"{rel.rsplit('/', 2)[0]}/README.md")


def _scaling(c: Cite) -> Finding | None:
    t = c.table("exp12_scaling/exp12/scaling.csv", "exp12/scaling.csv")
    law = c.table("exp12_scaling/exp12/law.csv", "exp12/law.csv")
    if t is None or law is None:
        return None
    rel, df = t
    plain = df[df.variant == "plain"].sort_values("n_train_sequences")
    if plain.empty or law[1].empty:
        return None
    size = plain.size_px.iloc[-1]
    first = c.row(t, variant="plain", size_px=size, n_train_sequences=plain.n_train_sequences.iloc[0])
    last = c.row(t, variant="plain", size_px=size, n_train_sequences=plain.n_train_sequences.iloc[-1])
    lr = c.row(law, size_px=law[1].size_px.iloc[0], width=law[1].width.iloc[0])
    text = (f"More data helps without reaching the bound: at {int(size)} px the RMSE / Cramér–Rao bound falls from "
            f"{c.ci(first, 'rmse_over_crb', 'lo', 'hi', 1)} at {int(first['n_train_sequences'])} training sequences "
            f"to {c.ci(last, 'rmse_over_crb', 'lo', 'hi', 1)} at {int(last['n_train_sequences'])} "
            f"({c.units(last)}); the fit c + a N^-alpha gives alpha {c.ci(lr, 'alpha', 'alpha_lo', 'alpha_hi')} and a "
            f"floor c of {c.ci(lr, 'c', 'c_lo', 'c_hi', 1)}")
    depth = df[(df.variant == "depth_oracle") & (df.n_train_sequences == last["n_train_sequences"])]
    if len(depth) == 1:
        d = c.row(t, variant="depth_oracle", n_train_sequences=int(last["n_train_sequences"]))
        overlap = d["lo"] <= last["hi"] and d["hi"] >= last["lo"]
        text += (f"; given the true depth the network is at {c.ci(d, 'rmse_over_crb', 'lo', 'hi', 1, 'x')}"
                 + (", inside the plain model's interval: what holds it back is reading the blur, not knowing the "
                    "geometry" if overlap else ", apart from the plain model's interval: the geometry is part of "
                    "the gap"))
    folder = rel.rsplit("/", 2)[0] if rel.count("/") > 1 else ""
    return Finding("How far more data goes (exp12)", text + "." + _control(c, folder, "sharp twin"),
                   f"{folder or 'exp12'}/README.md")


def _ego(c: Cite) -> Finding | None:
    t = c.table("exp10_motion_field_128/exp10/ego_motion.csv", "exp10_motion_field/exp10/ego_motion.csv",
                "exp10/ego_motion.csv")
    if t is None:
        return None
    rel, df = t
    keys = dict(method="motion_field", domain="handheld", shutter="global")
    rows = {a: c.row(t, **keys, target=a) for a in ("wx_dps", "wy_dps", "wz_dps", "vx_mps", "vy_mps")}
    if None in rows.values():
        return None
    rot = ", ".join(f"{a[:2]} {c.ci(rows[a], 'over_zero_velocity', 'ratio_lo', 'ratio_hi')}"
                    for a in ("wx_dps", "wy_dps", "wz_dps"))
    tra = ", ".join(f"{a[:2]} {c.ci(rows[a], 'over_zero_velocity', 'ratio_lo', 'ratio_hi')}" for a in ("vx_mps", "vy_mps"))
    size = int(rows["wx_dps"]["size_px"]) if "size_px" in rows["wx_dps"] else "?"
    worse = all(rows[a]["ratio_lo"] > 1 for a in ("vx_mps", "vy_mps"))
    read = all(rows[a]["ratio_hi"] < 1 for a in ("wx_dps", "wy_dps", "wz_dps"))
    text = (f"One hand-held frame ({size} px, global shutter) gives the camera's rotation at RMSE / zero-velocity "
            f"RMSE {rot}" + (" (read on every axis)" if read else "") + f", and its lateral translation at {tra}"
            + (": worse than answering 'not moving'" if worse else "") + f" ({c.units(rows['wx_dps'])}).")
    return Finding("Ego-motion from one frame (exp10)", text, f"{rel.rsplit('/', 2)[0]}/README.md")


def _versus_vo(c: Cite) -> Finding | None:
    t = c.table("exp1/metrics.csv")
    if t is None:
        return None
    cnn = c.row(t, model="velocity_blurred", test_domain="blurred")
    vo = c.row(t, model="two_frame_ground_plane_vo", test_domain="blurred")
    mean = c.row(t, model="mean_baseline(blurred)", test_domain="blurred")
    if None in (cnn, vo, mean):
        return None
    text = (f"On the study's blurred street frames one image gives speed at an MAE of {c.n(cnn, 'mae_mps')} m/s "
            f"({int(cnn['n'])} test frames), against {c.n(vo, 'mae_mps')} m/s for two-frame ground-plane VO on the "
            f"{int(vo['n'])} frames it measured and {c.n(mean, 'mae_mps')} m/s for the mean; exp1's table gives "
            "point estimates, so this comparison has no interval and is not judged.")
    return Finding("One frame against two (exp1)", text, "exp1/README.md")


FINDINGS = (_blur_or_context, _onset, _camera, _exposure_input, _bound, _scaling, _ego, _versus_vo)


def findings(reports_dir: Path) -> tuple[list[Finding], list[str]]:
    """The findings whose tables are under reports_dir, and the names of those whose tables are not."""
    out, absent = [], []
    for make in FINDINGS:
        c = Cite(reports_dir)
        f = make(c)
        if f is None:
            absent.append(make.__name__.strip("_").replace("_", " "))
            continue
        f.numbers = c.numbers
        out.append(f)
    return out, absent


def findings_section(reports_dir: Path, smoke: bool = False) -> list[str]:
    """Markdown lines of 'What the study found': one sentence a finding, its link and the revision it was made at."""
    found, absent = findings(reports_dir)
    if not found:
        return []
    lines = ["## What the study found", ""]
    if smoke:
        lines += ["*A smoke-scale run: these sentences show the section working; their numbers are not findings.*", ""]
    for f in found:
        rev = revision(reports_dir, f.link.rsplit("/", 1)[0])
        lines.append(f"- **{f.title}.** {f.text} ([report]({f.link}), made at `{rev}`)")
    if absent:
        lines += ["", f"Not in these reports (no table to read): {', '.join(absent)}."]
    return lines + [""]
