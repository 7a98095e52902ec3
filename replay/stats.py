"""The statistical tests of the seed studies, reported the way R and the papers report them.

Thin wrappers over scipy, pingouin, statsmodels and scikit-posthocs. Each test returns a small
frozen dataclass of plain floats/ints/strs (``dataclasses.asdict`` gives JSON-ready dicts) with
``report()`` (APA/R-style text such as ``t(9) = -4.06, p = .003, d = -1.28``) and ``stars``
(``***`` p < .001, ``**`` p < .01, ``*`` p < .05, ``n.s.`` otherwise).

Where a library's convention differs from R's, the value is converted to R's and a comment says
so: the Wilcoxon statistic is R's V (scipy reports min(W+, W-)), Tukey differences are R's
``b - a`` (pingouin reports ``a - b``), Cohen's d for paired data is d_z (pingouin's default is d_av).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pingouin as pg
import scikit_posthocs as sp
import statsmodels.formula.api as smf
from scipy import stats as ss

ArrayLike = Sequence[float] | np.ndarray | pd.Series


def stars(p: float) -> str:
    """``***`` p < .001, ``**`` p < .01, ``*`` p < .05, ``n.s.`` otherwise."""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else "n.s."


def fmt_p(p: float) -> str:
    """APA style: ``p = .046``, ``p < .001``, ``p > .999`` (no leading zero)."""
    if p < 0.001:
        return "p < .001"
    if p > 0.999:
        return "p > .999"
    return "p = " + f"{p:.3f}".lstrip("0")


def _df(x: float) -> str:
    """Degrees of freedom: ``9`` when whole, ``12.79`` when corrected."""
    return f"{x:.0f}" if float(x).is_integer() else f"{x:.2f}"


class _Stars:
    p: float

    @property
    def stars(self) -> str:
        return stars(self.p)


@contextmanager
def _quiet() -> Iterator[None]:
    """Silence the libraries' internal deprecation chatter (e.g. pingouin on pandas 3)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        yield


def _pair(a: ArrayLike, b: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples must be 1-D and of equal length, not {a.shape} and {b.shape}")
    return a, b


# --- two paired samples ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Normality(_Stars):
    """Shapiro–Wilk: ``W``, ``p``, ``n``; ``normal`` is ``p >= alpha``. Same algorithm (AS R94) as R."""

    W: float
    p: float
    n: int
    alpha: float
    normal: bool

    def report(self) -> str:
        return f"W = {self.W:.2f}, {fmt_p(self.p)}"


def shapiro(x: ArrayLike, alpha: float = 0.05) -> Normality:
    """R's ``shapiro.test(x)``."""
    x = np.asarray(x, dtype=float)
    res = ss.shapiro(x)
    return Normality(float(res.statistic), float(res.pvalue), int(x.size), alpha, bool(res.pvalue >= alpha))


@dataclass(frozen=True)
class PairedT(_Stars):
    """Paired t-test of ``a - b`` (R's ``t.test(a, b, paired = TRUE)``).

    ``d`` is Cohen's d_z = mean(a - b) / sd(a - b) (= t / sqrt(n)), the one HRC papers report with
    a paired t; ``d_av`` = mean diff / sqrt((sd_a² + sd_b²) / 2) (Cumming 2012, pingouin's default).
    ``ci_low``/``ci_high`` is the ``confidence`` CI of the mean difference, as R prints it.
    """

    t: float
    df: int
    p: float
    d: float
    d_av: float
    mean_diff: float
    ci_low: float
    ci_high: float
    confidence: float
    n: int
    alternative: str

    def report(self) -> str:
        return f"t({self.df}) = {self.t:.2f}, {fmt_p(self.p)}, d = {self.d:.2f}"


def paired_t(a: ArrayLike, b: ArrayLike, alternative: str = "two-sided", confidence: float = 0.95) -> PairedT:
    """Paired t-test; ``alternative`` as in R (``"greater"``: a > b)."""
    a, b = _pair(a, b)
    res = ss.ttest_rel(a, b, alternative=alternative)
    ci = res.confidence_interval(confidence_level=confidence)
    with _quiet():
        d_z = pg.compute_effsize(a, b, paired=True, eftype="cohen_dz")
        d_av = pg.compute_effsize(a, b, paired=True, eftype="cohen")
    return PairedT(
        float(res.statistic), int(res.df), float(res.pvalue), float(d_z), float(d_av),
        float(np.mean(a - b)), float(ci.low), float(ci.high), confidence, int(a.size), alternative,
    )  # fmt: skip


@dataclass(frozen=True)
class Wilcoxon(_Stars):
    """Wilcoxon signed-rank test of ``a - b``, as R's ``wilcox.test(a, b, paired = TRUE)``.

    ``V``: R's statistic, the sum of the ranks of the positive differences (scipy's two-sided
    statistic is min(W+, W-) instead). Zero differences are dropped (R; scipy ``zero_method="wilcox"``);
    ``n`` counts the pairs used, ``n_zeros`` the pairs dropped. ``p``: as R's default, exact when
    ``n < 50`` with no ties and no zeros, otherwise the normal approximation with tie-corrected
    variance and continuity correction; ``method`` says which. ``Z``: the normal approximation
    *without* continuity correction (tie-corrected, zeros dropped, as SPSS prints it), signed so that
    Z > 0 when a > b; ``r = Z / sqrt(n)`` with ``n`` the non-zero pairs (Rosenthal's r).
    """

    V: float
    p: float
    Z: float
    r: float
    n: int
    n_zeros: int
    method: str
    alternative: str

    def report(self) -> str:
        return f"V = {self.V:g}, {fmt_p(self.p)}, r = {self.r:.2f}"


def wilcoxon(a: ArrayLike, b: ArrayLike, alternative: str = "two-sided") -> Wilcoxon:
    """Signed-rank test; ``alternative`` as in R (``"greater"``: a > b)."""
    a, b = _pair(a, b)
    d = a - b
    nz = d[d != 0]
    if nz.size == 0:
        raise ValueError("all paired differences are zero")
    ranks = ss.rankdata(np.abs(nz))
    V = float(ranks[nz > 0].sum())  # R's V; scipy's two-sided statistic would be min(V, n(n+1)/2 - V)
    exact = nz.size < 50 and np.unique(ranks).size == ranks.size and nz.size == d.size
    method = "exact" if exact else "asymptotic"
    res = ss.wilcoxon(d, zero_method="wilcox", correction=True, alternative=alternative, method=method)
    z = ss.wilcoxon(d, zero_method="wilcox", correction=False, method="asymptotic").zstatistic
    Z = float(abs(z) * np.sign(V - nz.size * (nz.size + 1) / 4))
    return Wilcoxon(
        V, float(res.pvalue), Z, Z / float(np.sqrt(nz.size)), int(nz.size), int(d.size - nz.size),
        method, alternative,
    )  # fmt: skip


@dataclass(frozen=True)
class PairedComparison(_Stars):
    """``compare_paired``: ``test`` ("paired t" or "Wilcoxon"), ``normality`` (Shapiro–Wilk on
    a − b, the reason) and ``result`` (the chosen test's result)."""

    test: str
    normality: Normality
    result: PairedT | Wilcoxon

    @property
    def p(self) -> float:  # type: ignore[override]
        return self.result.p

    def report(self) -> str:
        why = "normal" if self.normality.normal else "not normal"
        return f"{self.result.report()} ({self.test}; differences {why}: {self.normality.report()})"


def compare_paired(a: ArrayLike, b: ArrayLike, alpha: float = 0.05) -> PairedComparison:
    """Paired t when the differences a − b pass Shapiro–Wilk at ``alpha``, otherwise Wilcoxon."""
    a, b = _pair(a, b)
    norm = shapiro(a - b, alpha)
    if norm.normal:
        return PairedComparison("paired t", norm, paired_t(a, b))
    return PairedComparison("Wilcoxon", norm, wilcoxon(a, b))


@dataclass(frozen=True)
class BootstrapCI:
    """Bootstrap CI of ``stat`` of the paired differences a − b (resampling pairs).

    ``estimate`` = stat(a − b); ``low``/``high``: scipy.stats.bootstrap on the differences with
    ``method`` ("BCa" by default, or "percentile"/"basic"), ``n_boot`` resamples, and
    ``numpy.random.default_rng(seed)``: same seed, same interval.
    """

    estimate: float
    low: float
    high: float
    confidence: float
    method: str
    n_boot: int
    seed: int
    n: int

    def report(self) -> str:
        pct = f"{100 * self.confidence:g}%"
        return (
            f"M = {self.estimate:.2f}, {pct} CI [{self.low:.2f}, {self.high:.2f}] "
            f"({self.method} bootstrap, {self.n_boot} resamples)"
        )


def bootstrap_ci_paired(
    a: ArrayLike,
    b: ArrayLike,
    stat: Callable[..., float] = np.mean,
    n_boot: int = 10000,
    confidence: float = 0.95,
    seed: int = 0,
    method: str = "BCa",
) -> BootstrapCI:
    """Seeded bootstrap CI of ``stat(a - b)``; ``stat`` may take ``axis`` (vectorised) or not."""
    a, b = _pair(a, b)
    d = a - b
    rng = np.random.default_rng(seed)
    res = ss.bootstrap(
        (d,), stat, n_resamples=n_boot, confidence_level=confidence, method=method, random_state=rng
    )
    ci = res.confidence_interval
    return BootstrapCI(
        float(stat(d)), float(ci.low), float(ci.high), confidence, method, n_boot, seed, d.size
    )


# --- ANOVA and its non-parametric counterpart ------------------------------------------------------


#: Sphericity corrections ``rm_anova`` may apply where Mauchly's test rejects (p < .05).
SPHERICITY = ("gg", "hf", "none")
_SPHERICITY_NAMES = {"gg": "Greenhouse–Geisser", "hf": "Huynh–Feldt"}


@dataclass(frozen=True)
class RmAnova(_Stars):
    """One-way repeated-measures ANOVA (pingouin ``rm_anova``; subjects with a missing cell dropped).

    ``F``, ``df1``, ``df2``, ``p`` (uncorrected); Mauchly's ``mauchly_W``/``mauchly_p`` (1 and 1
    with two levels, where sphericity holds trivially; pingouin ``sphericity``); Greenhouse–Geisser
    ``eps_gg``/``p_gg`` and Huynh–Feldt ``eps_hf``/``p_hf`` (pingouin ``epsilon``; it caps HF at
    1, as SPSS does; R's car prints it uncapped but also corrects with min(1, eps)); partial
    ``np2`` = SS/(SS + SS_error) and generalised ``ng2`` (Bakeman 2005).

    ``sphericity`` is the rule ``report()`` and ``stars`` follow: where Mauchly's p < .05, the
    df and p corrected by Greenhouse–Geisser (``"gg"``, what most papers do, the default) or by
    Huynh–Feldt (``"hf"``, what the co-manipulation thesis does); ``"none"`` never corrects.
    """

    F: float
    df1: int
    df2: int
    p: float
    mauchly_W: float
    mauchly_p: float
    eps_gg: float
    p_gg: float
    eps_hf: float
    p_hf: float
    np2: float
    ng2: float
    n_subjects: int
    k: int
    sphericity: str = "gg"

    @property
    def corrected(self) -> bool:
        return self.sphericity != "none" and self.mauchly_p < 0.05

    @property
    def eps(self) -> float:
        """The epsilon applied (1 when uncorrected)."""
        if not self.corrected:
            return 1.0
        return self.eps_hf if self.sphericity == "hf" else self.eps_gg

    @property
    def p_used(self) -> float:
        """The p the report gives: corrected by the rule's epsilon where Mauchly rejects."""
        if not self.corrected:
            return self.p
        return self.p_hf if self.sphericity == "hf" else self.p_gg

    @property
    def stars(self) -> str:
        return stars(self.p_used)

    def report(self) -> str:
        if self.corrected:
            df1, df2 = self.eps * self.df1, self.eps * self.df2
            return (
                f"F({df1:.2f}, {df2:.2f}) = {self.F:.2f}, {fmt_p(self.p_used)}, "
                f"η²p = {self.np2:.2f} ({_SPHERICITY_NAMES[self.sphericity]})"
            )
        return f"F({self.df1}, {self.df2}) = {self.F:.2f}, {fmt_p(self.p)}, η²p = {self.np2:.2f}"


def rm_anova(data: pd.DataFrame, dv: str, within: str, subject: str, sphericity: str = "gg") -> RmAnova:
    """Long-format ``data``, one row per subject × level of ``within``; ``sphericity``: the
    correction applied where Mauchly's test rejects (``SPHERICITY``, see ``RmAnova``)."""
    if sphericity not in SPHERICITY:
        raise ValueError(f"sphericity must be one of {', '.join(SPHERICITY)}, not {sphericity!r}")
    kw = dict(data=data, dv=dv, within=within, subject=subject)
    with _quiet():
        aov = pg.rm_anova(**kw, correction=True, detailed=True)
        sph = pg.sphericity(**kw)
        eps_gg = float(pg.epsilon(**kw, correction="gg"))
        eps_hf = float(pg.epsilon(**kw, correction="hf"))
    eff, err = aov.iloc[0], aov.iloc[1]
    F, df1, df2 = float(eff["F"]), int(eff["DF"]), int(err["DF"])
    p = float(eff["p_unc"])
    p_gg = float(eff.get("p_GG_corr", p))  # pingouin leaves it out with two levels (eps = 1)
    p_hf = float(ss.f.sf(F, eps_hf * df1, eps_hf * df2))
    # (spher, W, chi2, dof, pval); a plain tuple with two levels, where W is NaN and p is 1
    W = 1.0 if np.isnan(sph[1]) else float(sph[1])
    np2 = float(eff["SS"] / (eff["SS"] + err["SS"]))
    return RmAnova(
        F, df1, df2, p, W, float(sph[4]), eps_gg, p_gg, eps_hf, p_hf, np2, float(eff["ng2"]),
        df2 // df1 + 1, df1 + 1,  # n after pingouin's listwise deletion
        sphericity,
    )  # fmt: skip


@dataclass(frozen=True)
class Anova(_Stars):
    """One-way between-subjects ANOVA (R's ``summary(aov(dv ~ between))``); ``np2`` = η² here."""

    F: float
    df1: int
    df2: int
    p: float
    np2: float

    def report(self) -> str:
        return f"F({self.df1}, {self.df2}) = {self.F:.2f}, {fmt_p(self.p)}, η² = {self.np2:.2f}"


def anova_oneway(data: pd.DataFrame, dv: str, between: str) -> Anova:
    with _quiet():
        aov = pg.anova(data=data, dv=dv, between=between, detailed=True)
    eff, err = aov.iloc[0], aov.iloc[1]
    return Anova(float(eff["F"]), int(eff["DF"]), int(err["DF"]), float(eff["p_unc"]), float(eff["np2"]))


@dataclass(frozen=True)
class TukeyRow(_Stars):
    """One Tukey HSD comparison. ``diff`` = mean_b − mean_a, R's ``b-a`` row of ``TukeyHSD``
    (pingouin reports mean_a − mean_b; converted); ``p`` is the adjusted p (R's ``p adj``)."""

    a: str
    b: str
    mean_a: float
    mean_b: float
    diff: float
    se: float
    p: float

    @property
    def p_adj(self) -> float:
        return self.p

    def report(self) -> str:
        return f"{self.b}-{self.a}: diff = {self.diff:.2f}, {fmt_p(self.p)}"


def tukey_hsd(data: pd.DataFrame, dv: str, between: str) -> list[TukeyRow]:
    """All pairs (pingouin ``pairwise_tukey``), levels in sorted order as R orders factor levels."""
    with _quiet():
        tk = pg.pairwise_tukey(data=data, dv=dv, between=between)
    return [
        TukeyRow(
            str(r.A),
            str(r.B),
            float(r.mean_A),
            float(r.mean_B),
            -float(r.diff),
            float(r.se),
            float(r.p_tukey),
        )  # fmt: skip
        for r in tk.itertuples()
    ]


@dataclass(frozen=True)
class Friedman(_Stars):
    """Friedman test (R's ``friedman.test``, tie-corrected): ``chi2``, ``df``, ``p`` and
    Kendall's ``W`` = chi2 / (n (k − 1))."""

    chi2: float
    df: int
    p: float
    W: float
    n_subjects: int

    def report(self) -> str:
        return f"χ²({self.df}) = {self.chi2:.2f}, {fmt_p(self.p)}, W = {self.W:.2f}"


def friedman(data: pd.DataFrame, dv: str, within: str, subject: str) -> Friedman:
    with _quiet():
        res = pg.friedman(data=data, dv=dv, within=within, subject=subject).iloc[0]
    return Friedman(
        float(res["Q"]), int(res["ddof1"]), float(res["p_unc"]), float(res["W"]), int(data[subject].nunique())
    )


@dataclass(frozen=True)
class PosthocRow(_Stars):
    a: str
    b: str
    p: float


@dataclass(frozen=True)
class FriedmanPosthoc:
    """All-pairs post-hoc after Friedman (scikit-posthocs): ``method``, ``levels``, ``rows`` (one
    per unordered pair, in ``levels`` order); ``matrix`` gives the symmetric p matrix."""

    method: str
    p_adjust: str | None
    levels: tuple[str, ...]
    rows: tuple[PosthocRow, ...]

    @property
    def matrix(self) -> dict[str, dict[str, float]]:
        m = {x: {y: 1.0 for y in self.levels} for x in self.levels}
        for r in self.rows:
            m[r.a][r.b] = m[r.b][r.a] = r.p
        return m

    def report(self) -> str:
        return "; ".join(f"{r.a} vs {r.b}: {fmt_p(r.p)}" for r in self.rows)


def friedman_posthoc(
    data: pd.DataFrame,
    dv: str,
    within: str,
    subject: str,
    method: str = "nemenyi",
    p_adjust: str | None = None,
) -> FriedmanPosthoc:
    """``method``: "nemenyi" (Nemenyi 1963 / Demšar 2006, already family-wise) or "conover"
    (Conover 1999; unadjusted unless ``p_adjust``, e.g. "holm", as R's PMCMRplus ``p.adjust.method``)."""
    kw = dict(y_col=dv, group_col=within, block_col=subject, block_id_col=subject, melted=True)
    with _quiet():
        if method == "nemenyi":
            if p_adjust is not None:
                raise ValueError("the Nemenyi test is already adjusted; p_adjust applies to conover")
            m = sp.posthoc_nemenyi_friedman(data, **kw)
        elif method == "conover":
            m = sp.posthoc_conover_friedman(data, **kw, p_adjust=p_adjust)
        else:
            raise ValueError(f"method must be 'nemenyi' or 'conover', not {method!r}")
    levels = tuple(str(x) for x in m.index)
    rows = tuple(
        PosthocRow(levels[i], levels[j], float(m.iloc[i, j]))
        for i in range(len(levels))
        for j in range(i + 1, len(levels))
    )
    return FriedmanPosthoc(method, p_adjust, levels, rows)


@dataclass(frozen=True)
class RankPairRow(_Stars):
    """One pair of ``friedman_tukey_kramer``: mean within-subject ranks, their difference
    ``diff`` = mean_rank_b − mean_rank_a, its standard error ``se``, the studentized range
    statistic ``q`` and its family-wise ``p``."""

    a: str
    b: str
    mean_rank_a: float
    mean_rank_b: float
    diff: float
    se: float
    q: float
    p: float

    def report(self) -> str:
        return f"{self.b}-{self.a}: Δrank = {self.diff:.2f}, {fmt_p(self.p)}"


def friedman_tukey_kramer(data: pd.DataFrame, dv: str, within: str, subject: str) -> list[RankPairRow]:
    """Tukey–Kramer comparisons of the mean ranks after a Friedman test, as MATLAB's
    ``multcompare`` does on ``friedman``'s stats (its default ``"tukey-kramer"``).

    Each subject's values are ranked across the levels (ties get their mean rank,
    ``scipy.stats.rankdata``); for levels a and b, the difference of the mean ranks over the n
    subjects has the standard error ``se = sqrt(2 σ² / n)`` with σ² = Σ (r − (k + 1)/2)² /
    (n (k − 1)), the ranks' variance (k(k + 1)/12 without ties); ``q = |diff| √2 / se`` is
    referred to the studentized range distribution of k means with infinite df
    (``scipy.stats.studentized_range.sf``). Without ties this equals the Nemenyi test
    (``friedman_posthoc``); a test checks that. Subjects with a missing level are dropped."""
    wide = data.pivot_table(index=subject, columns=within, values=dv, aggfunc="mean").dropna()
    levels = [str(c) for c in wide.columns]
    n, k = wide.shape
    if n < 2 or k < 2:
        raise ValueError("friedman_tukey_kramer needs at least 2 subjects and 2 levels")
    r = ss.rankdata(wide.to_numpy(dtype=float), axis=1)
    mean_rank = r.mean(axis=0)
    sigma2 = float(((r - (k + 1) / 2.0) ** 2).sum() / (n * (k - 1)))
    se = float(np.sqrt(2.0 * sigma2 / n))
    rows = []
    for i in range(k):
        for j in range(i + 1, k):
            diff = float(mean_rank[j] - mean_rank[i])
            q = abs(diff) * np.sqrt(2.0) / se if se > 0 else 0.0
            p = float(ss.studentized_range.sf(q, k, np.inf)) if se > 0 else 1.0
            ranks_ij = float(mean_rank[i]), float(mean_rank[j])
            rows.append(RankPairRow(levels[i], levels[j], *ranks_ij, diff, se, float(q), min(p, 1.0)))
    return rows


# --- mixed models ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class FixedEffect(_Stars):
    """``estimate``, ``se``, ``t`` = estimate / se (the Wald statistic; statsmodels calls it z),
    ``p`` from the normal reference distribution (statsmodels; lmerTest's Satterthwaite df would give
    slightly larger p with few participants), and the Wald 95% CI."""

    term: str
    estimate: float
    se: float
    t: float
    p: float
    ci_low: float
    ci_high: float

    def report(self) -> str:
        return f"{self.term}: b = {self.estimate:.2f}, SE = {self.se:.2f}, t = {self.t:.2f}, {fmt_p(self.p)}"


@dataclass(frozen=True)
class MixedModel:
    """Linear mixed model (statsmodels ``mixedlm``, lme4's ``lmer(formula + (re | group))``).

    ``fixed``: one row per fixed effect; ``re_variances``: (name, variance) of the random effects,
    ``residual_variance``; ``converged`` is False when the optimiser or the Hessian warned.
    """

    formula: str
    group: str
    re_formula: str | None
    reml: bool
    fixed: tuple[FixedEffect, ...]
    re_variances: tuple[tuple[str, float], ...]
    residual_variance: float
    loglik: float
    n_obs: int
    n_groups: int
    converged: bool

    @property
    def stars(self) -> dict[str, str]:
        return {f.term: f.stars for f in self.fixed}

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame([vars(f) for f in self.fixed]).set_index("term")

    def report(self) -> str:
        return "\n".join(f.report() for f in self.fixed)


def mixed_model(
    data: pd.DataFrame, formula: str, group: str, re_formula: str | None = None, reml: bool = True
) -> MixedModel:
    """Random intercept per ``group`` (and slopes with ``re_formula``, e.g. ``"~condition"``);
    REML by default, as lme4. The fit is deterministic (no random starts)."""
    model = smf.mixedlm(formula, data, groups=data[group], re_formula=re_formula)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit = model.fit(reml=reml)
    warned = any("converge" in str(w.message).lower() or "hessian" in str(w.message).lower() for w in caught)
    k = model.k_fe
    ci = fit.conf_int().iloc[:k]
    fixed = tuple(
        FixedEffect(
            str(name),
            float(fit.fe_params.iloc[i]),
            float(fit.bse_fe.iloc[i]),
            float(fit.tvalues.iloc[i]),
            float(fit.pvalues.iloc[i]),
            float(ci.iloc[i, 0]),
            float(ci.iloc[i, 1]),
        )  # fmt: skip
        for i, name in enumerate(fit.fe_params.index)
    )
    cov = fit.cov_re
    re_var = tuple((str(n), float(cov.loc[n, n])) for n in cov.index)
    return MixedModel(
        formula, group, re_formula, reml, fixed, re_var, float(fit.scale), float(fit.llf),
        int(fit.nobs), len(model.group_labels), bool(fit.converged and not warned),
    )  # fmt: skip


# --- questionnaires --------------------------------------------------------------------------------


@dataclass(frozen=True)
class CronbachAlpha:
    """Cronbach's ``alpha`` with pingouin's F-based (Feldt) CI; complete cases only."""

    alpha: float
    ci_low: float
    ci_high: float
    confidence: float
    k: int
    n: int

    def report(self) -> str:
        pct = f"{100 * self.confidence:g}%"
        a, lo, hi = (f"{x:.2f}".replace("0.", ".", 1) for x in (self.alpha, self.ci_low, self.ci_high))
        return f"α = {a}, {pct} CI [{lo}, {hi}]"


def cronbach_alpha_ci(items: pd.DataFrame, confidence: float = 0.95) -> CronbachAlpha:
    """``items``: wide, one column per item, one row per respondent (listwise deletion)."""
    with _quiet():
        alpha, ci = pg.cronbach_alpha(data=items, nan_policy="listwise", ci=confidence)
    n = int(items.dropna().shape[0])
    return CronbachAlpha(float(alpha), float(ci[0]), float(ci[1]), confidence, int(items.shape[1]), n)


def cronbach_alpha(items: pd.DataFrame) -> float:
    """k/(k − 1) · (1 − Σ item variances / variance of the total); see ``cronbach_alpha_ci``."""
    return cronbach_alpha_ci(items).alpha


def reverse_code(df: pd.DataFrame, items: list[str], scale_min: float, scale_max: float) -> pd.DataFrame:
    """A copy of ``df`` with ``items`` recoded as ``scale_min + scale_max - x`` (1..7 → 7..1)."""
    missing = [c for c in items if c not in df.columns]
    if missing:
        raise KeyError(f"no such items: {missing}")
    out = df.copy()
    out[items] = scale_min + scale_max - out[items]
    return out
