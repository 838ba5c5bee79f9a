# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # From a study's trials to a controller
#
# This notebook uses only the public API of `assistme_study`: it loads a within-subject
# study (each participant drives with no assistance `NA`, the rule-based assistant `RB` and
# the assist-as-needed controller `ASC`), analyses it, plots it, solves a cost map and
# builds the controller on it. Replace the file name by your own trials.

# %%
import glob
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

import assistme_study as am

DATA = Path("data") if Path("data").is_dir() else Path("..") / "data"
trials = am.load_trials(DATA / "paper_trials_long.csv")
trials.data.head()

# %% [markdown]
# ## Analysis
# The penalised score `s = t + alpha * c` adds `alpha` seconds per collision. The result of
# each metric shows as a table in the notebook.

# %%
res = am.analyse(trials, alpha=5)
res["score"]

# %%
print(repr(res["collisions"]))

# %% [markdown]
# The figures return their matplotlib Axes, so they compose into one figure.

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
am.plot_scores(res, metric="score", ax=axes[0])
am.plot_scores(res, metric="collisions", ax=axes[1]);

# %% [markdown]
# How much does the conclusion depend on the penalty per collision?

# %%
am.alpha_sensitivity(trials, [0, 5, 10])[["alpha", "statistic", "pvalue", "exact_pvalue"]]

# %% [markdown]
# ## Effect sizes, another pairwise test, a p-value adjustment
# Each pair's Hodges-Lehmann shift (a - b) comes with its distribution-free interval at the
# level it attains (with 4 participants at most 87.5 %), the matched-pairs rank-biserial
# correlation and the common-language effect size.

# %%
res["score"].effects.table[["a", "b", "hl_estimate", "ci_low", "ci_high", "ci_level",
                            "rank_biserial"]]

# %%
holm = am.analyse(trials, posthoc="wilcoxon-exact", p_adjust="holm", metrics="score")
holm["score"].posthoc.table[["a", "b", "statistic", "pvalue", "p_adj", "r"]]

# %% [markdown]
# The same results as APA strings, ready for a paper.

# %%
am.study_apa(res)["metrics"]["score"]

# %% [markdown]
# ## Trial logs and the presentation order
# A simulated study writes one log per participant (one row per sample), trials in the order
# driven. Read back, the logs give the completion times and collisions, and their order the
# design (counterbalanced or not) and Friedman's test of position.

# %%
work = tempfile.mkdtemp()
sim = am.simulate_study(6, seed=1)
sim.write(os.path.join(work, "sim"))
logs = am.load_trials(sorted(glob.glob(os.path.join(work, "sim", "logs", "*.csv"))),
                      conditions=["NA", "RB", "ASC"])
from_logs = am.analyse(logs)
print(from_logs.order.design)
from_logs.order.to_frame()

# %%
fig, ax = plt.subplots(figsize=(9, 3.4), layout="constrained")
am.plot_trajectories(sim, "NA", ax=ax);

# %% [markdown]
# ## A report, and the size of the next study
# `build_report` writes report.md, a self-contained report.html, the tables and figures;
# `power` resamples the participants to estimate the rejection rate at other sizes.

# %%
ctx = am.build_report([str(DATA / "paper_trials_long.csv")], os.path.join(work, "report"))
sorted(os.listdir(os.path.join(work, "report")))

# %%
pw = am.power(DATA / "paper_trials_long.csv", participants=[4, 8, 12], studies=400, seed=1,
              metrics="score", tests="exact")
pw.rows[["n", "test", "power", "ci_low", "ci_high"]]

# %% [markdown]
# ## A cost map
# The minimum expected time to a safe stop for the naughty-child driver model, and its
# optimal supervisory control.

# %%
costmap = am.solve("naughty", penalty=False)
costmap

# %%
fig = plt.figure(figsize=(12, 4.2), layout="constrained")
am.plot_cost_map(costmap, kind="heatmap", ax=fig.add_subplot(1, 2, 1))
am.plot_policy(costmap, ax=fig.add_subplot(1, 2, 2));

# %% [markdown]
# ## The controller
# The ASC's speed boundary comes from the driver's maps with and without penalty.

# %%
maps = am.MapPair.from_solver("naughty")
boundary = am.asc_boundary(maps)
fit = am.fit_power_boundary(boundary)
fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), layout="constrained")
am.plot_safety_areas(boundary.areas, ax=axes[0])
am.plot_boundary(boundary, fit, ax=axes[1]);

# %%
asc = am.ASC(boundary)
results = am.closed_loop({"NA": am.NA(), "ASC": asc}, ["naughty"], plant=maps.plant,
                         n_episodes=200, seed=1)
[(r.controller, r.driver, round(r.hit_rate, 3)) for r in results]
