"""Report section: simulated studies on the `study` circuit.

Two simulated studies, each analysed end to end with :func:`assistme_study.analyse` (the same
tables as for the user's own data): the ``experienced`` pool of four participants (beside the
paper's table with ``--compare paper``), driving the controller set its calibration used (the
study's: the authors' deployed node and RB, :mod:`assistme_study.sim.controllers`), and the
``impaired`` pool, labelled illustrative wherever it appears when it is not calibrated to data.
Figures: trajectories over the circuit per condition, speed against the free distance ahead.
Table: the per-controller figures (collisions, impact speed, completion time, share of time
with the demand reduced). For a calibrated pool the section states, for each predicted moment
of its calibration, whether the simulator's prediction falls inside the calibration study's
95 % interval. Every sentence is computed from the results by a rule and appears only when its
condition holds; the paper is named only with ``--compare paper``.

The report's ``simulation`` section (:data:`assistme_study.report.build.SECTIONS`).
"""

from __future__ import annotations

import html
import os

import numpy as np

from .tables import fixed, fmt, html_table, markdown_table

__all__ = ["simulation_section", "EXPERIENCED_N", "IMPAIRED_N", "SEED"]

#: Participants of the two simulated studies, and their seed (same bytes each run).
EXPERIENCED_N = 4
IMPAIRED_N = 12
SEED = 0
#: The paper's Table (time in s, collisions), participants 1-4 x NA, RB, ASC.
PAPER_TABLE = {"NA": [(111, 0), (125, 1), (102, 0), (110, 1)],
               "RB": [(143, 0), (142, 0), (142, 0), (172, 1)],
               "ASC": [(132, 0), (136, 0), (133, 0), (148, 0)]}


def _free_ahead(res) -> np.ndarray:
    """True free distance straight ahead of the chair's front edge at every logged sample."""
    from ..sim.geometry import Chair, ray_cast

    lg = res.logs
    ch = Chair()
    x, y, th = (lg[c].to_numpy() for c in ("x_m", "y_m", "heading_rad"))
    ox, oy = x + ch.front * np.cos(th), y + ch.front * np.sin(th)
    return ray_cast(ox, oy, np.cos(th), np.sin(th), res.circuit.rects)


def _speed_profile(res, bins) -> pd.DataFrame:  # noqa: F821 - pandas imported lazily
    import pandas as pd

    d = _free_ahead(res)
    lg = res.logs.assign(free_m=d)
    lg = lg[(lg["contact"] == 0) & (lg["v_mps"] > 0.02)]
    lg = lg.assign(bin=pd.cut(lg["free_m"], bins))
    tab = (lg.groupby(["condition", "bin"], observed=False)["v_mps"].median().unstack(0)
           .reindex(columns=res.settings["conditions"]))
    tab.index = [f"{b.left:.2f}-{b.right:.2f}" for b in tab.index]
    tab.index.name = "free distance ahead (m)"
    return tab.reset_index()


def _plot_trajectories(res, path) -> str:
    from .figures import write_trajectories

    write_trajectories(res, path)   # axes in metres, contacts at the footprint
    return path


def _pool_label(res) -> str:
    """The pool's name, with "(illustrative)" when it is not calibrated to any data."""
    pool = res.pool_spec
    return f"{pool.name} pool" + ("" if pool.calibration else " (illustrative)")


def _plot_speed(profiles, path, illustrative=()) -> str:
    from .figures import new_figure, save_figure

    fig = new_figure(figsize=(4.2 * len(profiles), 3.4))
    axes = np.atleast_1d(fig.subplots(1, len(profiles)))
    for ax, (name, tab) in zip(axes, profiles.items(), strict=True):
        mids = [np.mean([float(v) for v in s.split("-")]) for s in tab.iloc[:, 0]]
        for cond in tab.columns[1:]:
            ax.plot(mids, tab[cond], marker="o", ms=3, label=cond)
        ax.set_xlabel("free distance ahead of the chair's front (m)")
        ax.set_ylabel("median speed (m/s)")
        ax.set_title(f"{name} pool" + ("" if name not in illustrative else " (illustrative)"),
                     fontsize=9)
        ax.legend(fontsize=7)
    save_figure(fig, path)
    return path


def _paper_beside(res) -> pd.DataFrame:  # noqa: F821
    import pandas as pd

    rows = []
    wt, wc = res.trials.wide("time_s"), res.trials.wide("collisions")
    for i, p in enumerate(wt.index):
        row = {"participant": p}
        for cond in ("NA", "RB", "ASC"):
            row[f"sim {cond}"] = f"{wt.loc[p, cond]:.0f} ({wc.loc[p, cond]:.0f})"
            if i < len(PAPER_TABLE[cond]):
                t, c = PAPER_TABLE[cond][i]
                row[f"paper {cond}"] = f"{t} ({c})"
        rows.append(row)
    return pd.DataFrame(rows)


def _s(x: float) -> str:
    """A mean time in the sentences: to 0.1 s (``137.2 s``, not ``137.225 s``)."""
    return fixed(x, 1)


def _pct(share: float) -> str:
    """A share as a percentage: whole percent from 10 % up, one decimal below it, and
    ``< 0.1`` for a share that is positive but rounds to 0.0 (``39``, ``4.5``)."""
    x = float(share) * 100
    if 0 < abs(x) < 0.05:
        return "< 0.1"
    return fixed(x, 0 if abs(x) >= 9.5 else 1)


def _sentences(name: str, res, an, tab, paper: bool = False) -> list[str]:
    """Statements about one simulated study, each only where its condition holds. Times
    are to 0.1 s, collisions per trial to 0.01, shares in whole percent (one decimal below
    10 %), Friedman's test in APA style."""
    from .apa import friedman_apa

    out = []
    t = dict(zip(tab["condition"], tab["time_mean_s"], strict=True))
    c = dict(zip(tab["condition"], tab["collisions_per_trial"], strict=True))
    order = sorted(t, key=t.get)
    out.append(f"{name}: mean completion time " + ", ".join(
        f"{k} {_s(t[k])} s" for k in order) + f"; {order[0]} is the fastest condition and "
        f"{order[-1]} the slowest.")
    if "ASC" in t and "RB" in t:
        if t["ASC"] < t["RB"]:
            gap = _s(t["RB"] - t["ASC"])
            out.append(f"ASC is faster than RB by {'less than 0.1' if gap == '0.0' else gap} s "
                       f"on average"
                       + (", as the paper found." if paper else "."))
        else:
            out.append(f"ASC is not faster than RB here: {_s(t['ASC'])} s against "
                       f"{_s(t['RB'])} s" + (" (the paper found ASC faster)." if paper
                                               else "."))
    if "NA" in c:
        for k in [k for k in c if k != "NA"]:
            if c["NA"] > 0:
                change = (c[k] - c["NA"]) / c["NA"]
                word = "fewer" if change < 0 else "more"
                out.append(f"{k}: {fixed(c[k], 2)} collisions per trial against NA's "
                           f"{fixed(c['NA'], 2)} ({_pct(abs(change))}% {word}).")
            elif c[k] > 0:
                out.append(f"{k}: {fixed(c[k], 2)} collisions per trial where NA had none.")
        if c["NA"] == 0 and all(v == 0 for v in c.values()):
            out.append("No condition had a collision.")
    f = an["score"].friedman
    verdict = "differ" if f.pvalue < 0.05 else "do not differ detectably"
    out.append(f"Friedman's test on the score (alpha = 5 s): {friedman_apa(f)}: the "
               f"conditions {verdict} at the 5% level.")
    unf = res.summary.loc[~res.summary["completed"].astype(bool)]
    if len(unf):
        by_p = {}
        for p, c in zip(unf["participant"], unf["condition"], strict=True):
            by_p.setdefault(p, []).append(str(c))
        out.append(f"{len(unf)} trial(s) did not finish within "
                   f"{fmt(res.settings['max_time_s'])} s and were stopped there (completed = 0, "
                   f"their time the cap): " + "; ".join(
                       f"{p} ({', '.join(cs)})" for p, cs in by_p.items()) + ".")
    red = dict(zip(tab["condition"], tab["reduced_share"], strict=True))
    lim = [k for k in red if red[k] > 0]
    if lim:
        out.append("Share of samples with the demand reduced: " + ", ".join(
            f"{k} {_pct(red[k])}%" for k in lim) + ".")
    return out


def _turn_cuts(res, window_s: float = 2.0) -> dict:
    """Per limiting condition: (contacts, contacts within ``window_s`` after the controller
    reduced a demand that was turning by more than 0.3 rad/s)."""
    out = {}
    lg, con = res.logs, res.contacts
    if not len(lg):
        return out
    dt = 1.0 / float(res.settings["rate_hz"])
    w = int(round(window_s / dt))
    for cond in res.settings["conditions"]:
        c = con[con["condition"] == cond]
        g = lg[lg["condition"] == cond]
        cut = ((g["vr_mps"] < g["vd_mps"] - 1e-9) & (g["omegad_radps"].abs() > 0.3)).to_numpy()
        if not cut.any() or not len(c):
            continue
        key = {pt: i for i, pt in enumerate(zip(g["participant"], g["t_s"].round(3),
                                                 strict=True))}
        n = 0
        for p, t in zip(c["participant"], c["t_s"], strict=True):
            i = key.get((p, round(float(t), 3)))
            if i is not None and cut[max(0, i - w):i + 1].any():
                n += 1
        out[cond] = (len(c), n)
    return out


def _validation_sentences(pool) -> list[str]:
    """For a calibrated pool: each predicted moment of its calibration against the
    calibration study's own 95 % interval (from the pool file's validation table)."""
    from ..sim.calibrate.moments import _MOMENT_WORDS, moment_texts

    cal = pool.calibration or {}
    val = cal.get("validation") or {}
    fitted = set(cal.get("conditions") or ())
    out = []
    for key, r in val.items():
        cond, moment = key.split("__", 1)
        if cond in fitted:
            continue
        inside = r["study_lo"] <= r["simulated"] <= r["study_hi"]
        sim, lo, hi = moment_texts(moment, r["simulated"], r["study_lo"], r["study_hi"])
        obs = fixed(r["observed"], len(sim.partition(".")[2]))
        out.append(f"{cond} {_MOMENT_WORDS.get(moment, moment)}: predicted "
                   f"{sim}, {'inside' if inside else 'outside'} the "
                   f"calibration study's 95% interval [{lo}, {hi}] (observed {obs}).")
    if out:
        n_in = sum("inside the" in s for s in out)
        out.insert(0, f"Calibrated on {cal.get('source', 'a study')} "
                      f"({', '.join(sorted(fitted))}); {n_in} of {len(out)} predictions of the "
                      f"other conditions fall inside that study's 95% intervals:")
    return out


def simulation_section(ctx, *, experienced_n: int = EXPERIENCED_N,
                       impaired_n: int = IMPAIRED_N, circuit="study",
                       seed: int = SEED) -> tuple[str, str]:
    """Markdown and HTML of the simulation section; tables and figures through ``ctx``.

    The keyword arguments make a smaller section (tests); the report uses the defaults.
    """
    import pandas as pd

    from ..analysis import analyse
    from ..sim.pool import load_pool
    from ..sim.study import default_controller_set
    from .tables import analysis_markdown

    studies = {name: ctx.simulated(name, n, seed=seed, circuit=circuit,
                                   controller_set=default_controller_set(load_pool(name)))
               for name, n in (("experienced", experienced_n), ("impaired", impaired_n))}
    illustrative = [k for k, r in studies.items() if not r.pool_spec.calibration]
    md = [f"## Simulated studies on the {studies['impaired'].circuit.name} circuit", ""]
    htm = [f"<h2>Simulated studies on the {studies['impaired'].circuit.name} circuit</h2>"]
    bins = np.arange(0.0, 2.85, 0.25)
    profiles = {}
    for name, res in studies.items():
        an = analyse(res.trials, alpha=5)
        tab = res.controller_table()
        ctx.table(f"sim_{name}_controllers", tab)
        ctx.table(f"sim_{name}_trials", res.to_frame())
        prof = _speed_profile(res, bins)
        profiles[name] = prof
        ctx.table(f"sim_{name}_speed_profile", prof)
        fig = _plot_trajectories(res, ctx.figure(f"sim_{name}_trajectories.png"))
        rel = os.path.relpath(fig, ctx.out)
        label = _pool_label(res)
        n_p = len(res.trials.participants)
        about = f"{n_p} participant{'' if n_p == 1 else 's'}, seed {res.seed}"
        text = _sentences(f"{label[:-1]}; {about})" if label.endswith(")")   # one parenthesis
                          else f"{label} ({about})", res, an, tab,
                          paper="paper" in ctx.compare)
        head = f"{label[:1].upper()}{label[1:]}"     # headings in sentence case
        cs = res.settings.get("controller_set")
        if cs:
            text.insert(0, "Controllers: " + (
                "the deployed set (the authors' node: two front sensors, nearest held "
                "reading, quadratic ASC boundary; RB its linear variant)" if cs == "paper" else
                "the toolkit's set (ASC2D over three front sensors)") + ".")
        if name in illustrative:
            text.insert(0, f"The {name} pool is illustrative: it is not calibrated to any "
                           f"data, so its numbers show what the simulator does, not what such "
                           f"users would do.")
        for cond, (n_c, n_cut) in _turn_cuts(res).items():
            text.append(f"{cond}: {n_cut} of {n_c} contacts came within 2 s after the "
                        f"controller reduced a turning demand (it scales the turn with the "
                        f"speed).")
        text += _validation_sentences(res.pool_spec)
        md += [f"### {head}", "", *[f"- {s}" for s in text], "",
               f"![{os.path.basename(rel)}]({rel})", "",
               "Per controller:", "", markdown_table(tab), ""]
        htm += [f"<h3>{html.escape(head)}</h3><ul>",
                *[f"<li>{html.escape(s)}</li>" for s in text], "</ul>",
                f'<img src="{html.escape(rel)}" width="520">', html_table(tab)]
        from ..sim.contacts import contact_kind_table  # issue 19: what each contact was

        kinds = contact_kind_table(res.contacts)
        ctx.table(f"sim_{name}_contact_kinds", kinds)
        md += ["Contacts by kind (contacts.csv `kind`; only \"frontal, sensed\" contacts are "
               "the 1-D certificate's subject):", "", markdown_table(kinds), ""]
        htm += [html_table(kinds)]
        if name == "experienced" and "paper" in ctx.compare:
            beside = _paper_beside(res)
            ctx.table("sim_experienced_vs_paper", beside)
            md += ["Simulated participants beside the paper's (time s (collisions)):", "",
                   markdown_table(beside), ""]
            htm += [html_table(beside)]
        md += [analysis_markdown(an, heading="####"), ""]
        htm += [f"<pre>{html.escape(analysis_markdown(an, heading='####'))}</pre>"]
    fig = _plot_speed(profiles, ctx.figure("sim_speed_profiles.png"), illustrative)
    rel = os.path.relpath(fig, ctx.out)
    md += ["### Speed near obstacles", "",
           "Median speed (samples not in contact, moving) against the true free distance "
           "straight ahead of the chair's front.", "", f"![{os.path.basename(rel)}]({rel})", ""]
    htm += ["<h3>Speed near obstacles</h3>", f'<img src="{html.escape(rel)}" width="620">']
    del pd
    return "\n".join(md), "\n".join(htm)
