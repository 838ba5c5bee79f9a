"""The work of one :func:`~assistme_study.planning.power` call: exact enumerations, then the
Monte Carlo rounds of each size, chunks read from the cache where they verify."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .cache import _cache_read, _cache_write
from .common import _merge_method, wilson_interval
from .engines import _Local
from .exact import _exact_counts
from .montecarlo import _chunks_between, _decided

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd


class _Sweep:
    """The work of one :func:`power` call: the exact enumerations, then the Monte Carlo
    rounds of each size (chunks from the cache where they verify, the others on the engine).
    A size's rounds depend only on its own earlier counts, so the numbers do not depend on
    the engine or on the order in which chunks finish; in-process the sizes run one after
    the other (a log line as each is finished), on Dask every open size's round at once."""

    def __init__(self, spec, src, plan, sizes, mets, n_cols, *, engine, targets,
                 max_studies, chunk_size, adaptive, cache_dir, base_key, progress, log):
        self.spec, self.src, self.plan, self.sizes, self.mets = spec, src, plan, sizes, mets
        self.n_cols, self.engine, self.targets = n_cols, engine, targets
        self.max_studies, self.chunk_size, self.adaptive = max_studies, chunk_size, adaptive
        self.cache_dir, self.base_key = cache_dir, base_key
        self.progress, self.log = progress, log
        self.data = src.effect if src.kind == "effect" else src.blocks
        self.exact: dict[tuple[int, str], dict] = {}
        self.counts: dict[int, np.ndarray] = {}
        self.done: dict[int, int] = {}
        self.exact_method: dict[int, str] = {}
        self.undecided: dict[int, bool] = {}
        self.bad = self.unstored = 0
        self.chunks_done = self.chunks_total = 0
        self.started = False
        # Monte Carlo sizes: the next round and the next chunk index
        self.state = {n: [0, 0] for n in sizes if self.mc_metrics(n)}

    def mc_metrics(self, n: int) -> list[str]:
        return [m for m in self.mets if self.plan[(n, m)][0] == "monte-carlo"]

    def chunk_spec(self, n: int) -> dict:
        return {**self.spec, "metrics": self.mc_metrics(n)}

    def run(self) -> None:
        try:
            if isinstance(self.engine, _Local):
                for n in self.sizes:
                    self._exact(n)
                    if n in self.state:
                        self._rounds([n])
                    else:
                        self._log(n)
            else:
                for n in self.sizes:
                    self._exact(n)
                    if n not in self.state:
                        self._log(n)
                self._rounds([n for n in self.sizes if n in self.state])
        finally:
            if self.started:
                self.engine.close()

    def _exact(self, n: int) -> None:
        for metric in self.mets:
            if self.plan[(n, metric)][0] == "exact":
                res = _exact_counts(self.spec, self.src.blocks, n, metric)
                self.exact[(n, metric)] = res
                if res["exact_method"]:
                    _merge_method(self.exact_method, n, res["exact_method"])

    def _plan_round(self, n: int) -> list[tuple[int, int, int]]:
        st = self.state[n]
        chunks = _chunks_between(n, st[1], self.done.get(n, 0), self.targets[st[0]],
                                 self.chunk_size)
        st[0] += 1
        st[1] += len(chunks)
        self.chunks_total += len(chunks)
        return chunks

    def _record(self, ch, res) -> None:
        n, _, m = ch
        arr = np.asarray(res["counts"], dtype=np.int64)
        self.counts[n] = arr if n not in self.counts else self.counts[n] + arr
        self.done[n] = self.done.get(n, 0) + m
        if res["exact_method"]:
            _merge_method(self.exact_method, n, res["exact_method"])
        self.chunks_done += 1
        if self.progress is not None:
            self.progress(self.chunks_done, self.chunks_total)

    def _finished(self, ch, res) -> None:
        if self.cache_dir is not None and not _cache_write(
                self.cache_dir, self.base_key, *ch, self.mc_metrics(ch[0]), res):
            self.unstored += 1
        self._record(ch, res)

    def _rounds(self, open_sizes: list[int]) -> None:
        while open_sizes:
            planned = [ch for n in open_sizes for ch in self._plan_round(n)]
            tasks = []
            for ch in planned:
                got = None
                if self.cache_dir is not None:
                    got, status = _cache_read(self.cache_dir, self.base_key, *ch,
                                              self.mc_metrics(ch[0]), self.n_cols)
                    self.bad += status == "bad"
                if got is not None:
                    self._record(ch, got)
                else:
                    tasks.append((self.chunk_spec(ch[0]), ch))
            if tasks:
                if not self.started:
                    self.engine.start(self.data)
                    self.started = True
                self.engine.run(tasks, self._finished)
            still = []
            for n in open_sizes:
                decided = _decided(self.counts[n], self.done[n])
                if self.state[n][0] < len(self.targets) and not decided:
                    still.append(n)
                else:
                    self.undecided[n] = self.adaptive and not decided
                    self._log(n)
            open_sizes = still

    def _log(self, n: int) -> None:
        if self.log is None:
            return
        parts = []
        ex = [m for m in self.mets if self.plan[(n, m)][0] == "exact"]
        if ex:
            comps = ", ".join(f"{self.plan[(n, m)][1]:,}" for m in ex)
            parts.append(f"exact for {', '.join(ex)} ({comps} compositions)")
        mc = self.mc_metrics(n)
        if mc:
            state = " (undecided at the cap)" if self.undecided.get(n) else ""
            parts.append(f"{self.done[n]:,} Monte Carlo studies for {', '.join(mc)}{state}")
        self.log(f"power: n = {n}: " + "; ".join(parts))

    def rows(self, cols) -> pd.DataFrame:
        import pandas as pd

        rows = []
        for n in self.sizes:
            mc = self.mc_metrics(n)
            for metric in self.mets:
                kind, comps = self.plan[(n, metric)]
                for ci, (test, pair) in enumerate(cols):
                    base = {"n": n, "metric": metric, "test": test, "pair": pair,
                            "method": kind}
                    # degenerate studies: counted for Iman-Davenport (decided by their exact
                    # p) and Conover (left out of the planning power); neither elsewhere
                    has_deg = test in ("iman-davenport", "conover")
                    has_excl = test == "conover"
                    if kind == "exact":
                        p, pe, dr = (float(x) for x in self.exact[(n, metric)]["probs"][ci])
                        pe = pe if has_excl else None
                        rows.append({**base, "studies": None, "rejections": None, "power": p,
                                     "ci_low": p, "ci_high": p, "degenerate": None,
                                     "degenerate_rate": dr if has_deg else None,
                                     "power_excluding_degenerate": pe,
                                     "ci_low_excluding_degenerate": pe,
                                     "ci_high_excluding_degenerate": pe,
                                     "compositions": comps})
                        continue
                    rej, rej_nd, deg = (int(x) for x in self.counts[n][mc.index(metric), ci])
                    N = self.done[n]
                    lo, hi = wilson_interval(rej, N)
                    lo2, hi2 = wilson_interval(rej_nd, N)
                    rows.append({**base, "studies": N, "rejections": rej, "power": rej / N,
                                 "ci_low": float(lo), "ci_high": float(hi),
                                 "degenerate": deg if has_deg else None,
                                 "degenerate_rate": deg / N if has_deg else None,
                                 "power_excluding_degenerate": rej_nd / N if has_excl else None,
                                 "ci_low_excluding_degenerate": float(lo2) if has_excl else None,
                                 "ci_high_excluding_degenerate": (float(hi2) if has_excl
                                                                  else None),
                                 "compositions": None})
        frame = pd.DataFrame(rows)
        for col in ("studies", "rejections", "degenerate", "compositions"):
            frame[col] = frame[col].astype("Int64")
        for col in ("degenerate_rate", "power_excluding_degenerate",
                    "ci_low_excluding_degenerate", "ci_high_excluding_degenerate"):
            frame[col] = frame[col].astype(float)
        return frame

    def cache_notes(self) -> list[str]:
        out = []
        if self.bad:
            many = self.bad != 1
            out.append(f"cache: {self.bad} chunk{'s' * many} in {self.cache_dir} did not "
                       f"verify (edited, corrupt or of other parameters) and "
                       f"{'were' if many else 'was'} recomputed")
        if self.unstored:
            out.append(f"cache: {self.unstored} chunk{'s' * (self.unstored != 1)} could not "
                       f"be stored in {self.cache_dir} (not writable there); the results "
                       f"are complete")
        return out
