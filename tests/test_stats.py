"""replay.stats against published reference values (R's documented examples and textbooks).

Where no published value is at hand, the test recomputes the textbook formula with plain numpy.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats as ss

from replay import stats as st

# R's `sleep` (Student 1908): extra hours of sleep of 10 patients under two drugs.
SLEEP1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0]
SLEEP2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4]

# R's ?wilcox.test example (Hollander & Wolfe 1973, p. 29): Hamilton depression scale, before/after.
HW_X = [1.83, 0.50, 1.62, 2.48, 1.68, 1.88, 1.55, 3.06, 1.30]
HW_Y = [0.878, 0.647, 0.598, 2.05, 1.06, 1.29, 1.06, 3.14, 1.29]

# R's ?friedman.test example RoundingTimes (Hollander & Wolfe 1973, p. 140): 22 players × 3 methods.
ROUNDING = np.array(
    [
        [5.40, 5.50, 5.55], [5.85, 5.70, 5.75], [5.20, 5.60, 5.50], [5.55, 5.50, 5.40],
        [5.90, 5.85, 5.70], [5.45, 5.55, 5.60], [5.40, 5.40, 5.35], [5.45, 5.50, 5.35],
        [5.25, 5.15, 5.00], [5.85, 5.80, 5.70], [5.25, 5.20, 5.10], [5.65, 5.55, 5.45],
        [5.60, 5.35, 5.45], [5.05, 5.00, 4.95], [5.50, 5.50, 5.40], [5.45, 5.55, 5.50],
        [5.55, 5.55, 5.35], [5.45, 5.50, 5.55], [5.50, 5.45, 5.25], [5.65, 5.60, 5.40],
        [5.70, 5.65, 5.55], [6.30, 6.30, 6.25],
    ]
)  # fmt: skip

# R's `PlantGrowth` (Dobson 1983): dried plant weights, control and two treatments.
PLANTS = {
    "ctrl": [4.17, 5.58, 5.18, 6.11, 4.50, 4.61, 5.17, 4.53, 5.33, 5.14],
    "trt1": [4.81, 4.17, 4.41, 3.59, 5.87, 3.83, 6.03, 4.89, 4.32, 4.69],
    "trt2": [6.31, 5.12, 5.54, 5.50, 5.37, 5.29, 4.92, 6.15, 5.80, 5.26],
}

# Field (2009), Discovering Statistics Using SPSS, 3rd ed., ch. 13 "Bushtucker trial": time to retch
# (s) of 8 celebrities eating 4 animals.
BUSHTUCKER = {
    "stick insect": [8, 9, 6, 5, 8, 7, 10, 12],
    "kangaroo testicle": [7, 5, 2, 3, 4, 5, 2, 6],
    "fish eye": [1, 2, 3, 1, 5, 6, 7, 8],
    "witchetty grub": [6, 5, 8, 9, 8, 7, 2, 1],
}


def long(wide: np.ndarray | dict, levels: list[str] | None = None) -> pd.DataFrame:
    df = pd.DataFrame(wide, columns=levels) if levels else pd.DataFrame(wide)
    df = df.rename_axis("subject").reset_index()
    return df.melt(id_vars="subject", var_name="cond", value_name="y")


def assert_json(res) -> None:
    json.dumps(dataclasses.asdict(res))


def test_formatting_and_stars():
    assert [st.stars(p) for p in (0.0004, 0.004, 0.04, 0.05, 0.3)] == ["***", "**", "*", "n.s.", "n.s."]
    assert st.fmt_p(0.0456) == "p = .046" and st.fmt_p(0.0002) == "p < .001" and st.fmt_p(1.0) == "p > .999"


def test_shapiro_sleep():
    # R: shapiro.test(sleep$extra) -> W = 0.94607, p-value = 0.3114
    res = st.shapiro(SLEEP1 + SLEEP2)
    assert res.W == pytest.approx(0.94607, abs=5e-6) and res.p == pytest.approx(0.3114, abs=5e-5)
    assert res.normal and res.stars == "n.s." and res.report() == "W = 0.95, p = .311"
    assert_json(res)


def test_paired_t_sleep():
    # R: t.test(extra ~ group, data = sleep, paired = TRUE) (the example in ?t.test / ?sleep):
    # t = -4.0621, df = 9, p-value = 0.002833, 95% CI -2.4598858 -0.7001142, mean difference -1.58
    res = st.paired_t(SLEEP1, SLEEP2)
    assert res.t == pytest.approx(-4.0621, abs=5e-5) and res.df == 9
    assert res.p == pytest.approx(0.002833, abs=5e-7)
    assert res.mean_diff == pytest.approx(-1.58)
    assert (res.ci_low, res.ci_high) == pytest.approx((-2.4598858, -0.7001142), abs=5e-8)
    d = np.subtract(SLEEP1, SLEEP2)
    assert res.d == pytest.approx(d.mean() / d.std(ddof=1))  # d_z
    assert res.d == pytest.approx(res.t / np.sqrt(10))
    sd_av = np.sqrt((np.var(SLEEP1, ddof=1) + np.var(SLEEP2, ddof=1)) / 2)
    assert res.d_av == pytest.approx(d.mean() / sd_av)
    assert res.report() == "t(9) = -4.06, p = .003, d = -1.28" and res.stars == "**"
    assert_json(res)


def test_wilcoxon_exact_hollander_wolfe():
    # R: wilcox.test(x, y, paired = TRUE) -> V = 40, p-value = 0.03906; alternative = "greater": 0.01953
    res = st.wilcoxon(HW_X, HW_Y)
    assert res.V == 40 and res.method == "exact" and res.n == 9 and res.n_zeros == 0
    assert res.p == pytest.approx(0.03906, abs=5e-6)
    assert st.wilcoxon(HW_X, HW_Y, alternative="greater").p == pytest.approx(0.01953, abs=5e-6)
    # Z without continuity correction: (V - n(n+1)/4) / sqrt(n(n+1)(2n+1)/24); r = Z / sqrt(n)
    z = (40 - 22.5) / np.sqrt(9 * 10 * 19 / 24)
    assert res.Z == pytest.approx(z) and res.r == pytest.approx(z / 3)
    assert res.report() == f"V = 40, p = .039, r = {z / 3:.2f}"
    assert_json(res)


def test_wilcoxon_ties_and_zero_sleep():
    # R: wilcox.test(extra ~ group, data = sleep, paired = TRUE) -> V = 0, p-value = 0.009091
    # (with the warnings "cannot compute exact p-value with ties / with zeroes")
    res = st.wilcoxon(SLEEP1, SLEEP2)
    assert res.V == 0 and res.method == "asymptotic" and res.n == 9 and res.n_zeros == 1
    assert res.p == pytest.approx(0.009091, abs=5e-7)
    # R's normal approximation by hand: zeros dropped, one pair of tied |d| (1.3), continuity 0.5
    n, sigma = 9, np.sqrt(9 * 10 * 19 / 24 - (2**3 - 2) / 48)
    assert res.p == pytest.approx(2 * ss.norm.cdf((0 - n * (n + 1) / 4 + 0.5) / sigma))
    assert res.Z == pytest.approx(-22.5 / sigma) and res.r == pytest.approx(-22.5 / sigma / 3)


def test_compare_paired_chooses_by_shapiro():
    # sleep: the differences fail Shapiro–Wilk (one patient gains 4.6 h) -> Wilcoxon
    res = st.compare_paired(SLEEP1, SLEEP2)
    assert not res.normality.normal and res.test == "Wilcoxon" and isinstance(res.result, st.Wilcoxon)
    assert res.p == res.result.p and res.stars == "**" and "Wilcoxon" in res.report()
    # differences at the normal quantiles pass -> paired t
    b = np.linspace(1, 5, 12)
    a = b + 0.5 + ss.norm.ppf((np.arange(1, 13) - 0.5) / 12)
    res = st.compare_paired(a, b)
    assert res.normality.normal and res.test == "paired t" and isinstance(res.result, st.PairedT)
    assert_json(res)


def test_bootstrap_seeded():
    a, b = SLEEP1, SLEEP2
    r1, r2 = st.bootstrap_ci_paired(a, b, seed=3), st.bootstrap_ci_paired(a, b, seed=3)
    assert r1 == r2
    r3 = st.bootstrap_ci_paired(a, b, seed=4)
    assert (r3.low, r3.high) != (r1.low, r1.high)
    assert r3.low == pytest.approx(r1.low, abs=0.15) and r3.high == pytest.approx(r1.high, abs=0.15)
    assert r1.estimate == pytest.approx(-1.58) and r1.low < -1.58 < r1.high < 0
    pct = st.bootstrap_ci_paired(a, b, stat=np.median, n_boot=2000, method="percentile")
    assert pct.low <= pct.estimate <= pct.high and pct.method == "percentile"
    assert "95% CI" in r1.report()
    assert_json(r1)


def test_rm_anova_field_bushtucker():
    # Field (2009), ch. 13 SPSS output: Mauchly W = .136, p = .047; GG eps = .533, HF eps = .666;
    # F(3, 21) = 3.79, p = .026; Greenhouse–Geisser p = .063; Huynh–Feldt p = .048
    res = st.rm_anova(long(BUSHTUCKER), "y", "cond", "subject")
    assert (res.df1, res.df2, res.k, res.n_subjects) == (3, 21, 4, 8)
    assert res.F == pytest.approx(3.79, abs=5e-3) and res.p == pytest.approx(0.026, abs=5e-4)
    assert res.mauchly_W == pytest.approx(0.136, abs=5e-4) and res.mauchly_p == pytest.approx(0.047, abs=5e-4)
    assert res.eps_gg == pytest.approx(0.533, abs=5e-4) and res.eps_hf == pytest.approx(0.666, abs=5e-4)
    assert res.p_gg == pytest.approx(0.063, abs=5e-4) and res.p_hf == pytest.approx(0.048, abs=5e-4)
    assert res.corrected and res.stars == "n.s."
    assert res.report().startswith("F(1.60, 11.19) = 3.79, p = .063")
    assert res.report().endswith("(Greenhouse–Geisser)")
    assert_json(res)


def _rm_by_hand(y: np.ndarray) -> tuple[float, float, float, float]:
    """F, partial and generalised eta², GG epsilon of a one-way RM ANOVA (n × k) from first principles."""
    n, k = y.shape
    grand = y.mean()
    ss_cond = n * ((y.mean(0) - grand) ** 2).sum()
    ss_subj = k * ((y.mean(1) - grand) ** 2).sum()
    ss_err = ((y - grand) ** 2).sum() - ss_cond - ss_subj
    F = (ss_cond / (k - 1)) / (ss_err / ((n - 1) * (k - 1)))
    S = np.cov(y, rowvar=False)
    C = np.eye(k) - 1 / k  # double-centre the covariance matrix (Greenhouse & Geisser 1959)
    Sc = C @ S @ C
    eps = np.trace(Sc) ** 2 / ((k - 1) * np.trace(Sc @ Sc))
    return F, ss_cond / (ss_cond + ss_err), ss_cond / (ss_cond + ss_subj + ss_err), eps


def test_rm_anova_matches_hand_computation():
    rng = np.random.default_rng(11)
    y = rng.normal(size=(12, 4)) + [0, 0.3, 0.8, 1.0] + rng.normal(size=(12, 1)) * 2
    y[:, 3] += rng.normal(size=12)  # unequal variances: sphericity violated a little
    res = st.rm_anova(long(y, ["a", "b", "c", "d"]), "y", "cond", "subject")
    F, np2, ng2, eps = _rm_by_hand(y)
    assert res.F == pytest.approx(F) and res.np2 == pytest.approx(np2) and res.ng2 == pytest.approx(ng2)
    assert res.eps_gg == pytest.approx(eps)
    assert 1 / 3 <= res.eps_gg <= res.eps_hf <= 1
    assert res.p <= res.p_hf <= res.p_gg
    hf = min(1.0, (12 * 3 * eps - 2) / (3 * (12 - 1 - 3 * eps)))  # Huynh & Feldt (1976)
    assert res.eps_hf == pytest.approx(hf)


def test_rm_anova_two_levels_is_paired_t():
    res = st.rm_anova(long(np.c_[SLEEP1, SLEEP2]), "y", "cond", "subject")
    assert res.F == pytest.approx(4.0621**2, rel=1e-4) and res.p == pytest.approx(0.002833, abs=5e-7)
    assert res.eps_gg == res.eps_hf == 1 and res.p_gg == res.p_hf == pytest.approx(res.p)
    assert not res.corrected and res.report().startswith("F(1, 9) = 16.50, p = .003")


def plants() -> pd.DataFrame:
    return pd.DataFrame([(g, w) for g, ws in PLANTS.items() for w in ws], columns=["group", "weight"])


def test_anova_plantgrowth():
    # R: summary(aov(weight ~ group, data = PlantGrowth)):
    # group Df 2, Sum Sq 3.766; Residuals Df 27, Sum Sq 10.492; F = 4.846, Pr(>F) = 0.0159
    res = st.anova_oneway(plants(), "weight", "group")
    assert (res.df1, res.df2) == (2, 27)
    assert res.F == pytest.approx(4.846, abs=5e-4) and res.p == pytest.approx(0.01591, abs=5e-6)
    assert res.np2 == pytest.approx(3.766 / (3.766 + 10.492), abs=1e-4)
    assert res.report() == "F(2, 27) = 4.85, p = .016, η² = 0.26" and res.stars == "*"
    assert_json(res)


def test_tukey_plantgrowth():
    # R: TukeyHSD(aov(weight ~ group, data = PlantGrowth)):
    # trt1-ctrl -0.371 p adj 0.3908711; trt2-ctrl 0.494 p 0.1979960; trt2-trt1 0.865 p 0.0120064
    rows = {(r.b, r.a): r for r in st.tukey_hsd(plants(), "weight", "group")}
    ref = {("trt1", "ctrl"): (-0.371, 0.3908711), ("trt2", "ctrl"): (0.494, 0.1979960),
           ("trt2", "trt1"): (0.865, 0.0120064)}  # fmt: skip
    assert rows.keys() == ref.keys()
    for key, (diff, p) in ref.items():
        assert rows[key].diff == pytest.approx(diff, abs=1e-9)
        assert rows[key].p_adj == pytest.approx(p, abs=1e-5)
    assert rows["trt2", "trt1"].report().startswith("trt2-trt1: diff = 0.8")
    assert rows["trt2", "trt1"].report().endswith(", p = .012") and rows["trt2", "trt1"].stars == "*"
    assert_json(rows["trt2", "trt1"])


def test_friedman_rounding_times():
    # R: friedman.test(RoundingTimes) -> Friedman chi-squared = 11.143, df = 2, p-value = 0.003805
    res = st.friedman(long(ROUNDING, ["Round Out", "Narrow Angle", "Wide Angle"]), "y", "cond", "subject")
    assert res.chi2 == pytest.approx(11.143, abs=5e-4) and res.df == 2
    assert res.p == pytest.approx(0.003805, abs=5e-7)
    assert res.W == pytest.approx(res.chi2 / (22 * 2)) and res.n_subjects == 22
    assert res.report() == "χ²(2) = 11.14, p = .004, W = 0.25" and res.stars == "**"
    assert_json(res)


def test_friedman_posthoc_nemenyi_formula():
    levels = ["Round Out", "Narrow Angle", "Wide Angle"]
    res = st.friedman_posthoc(long(ROUNDING, levels), "y", "cond", "subject")
    assert sorted(res.levels) == sorted(levels) and len(res.rows) == 3
    # Demšar (2006), eq. for the Nemenyi test: q = |R̄i − R̄j| / sqrt(k(k + 1) / (6N)),
    # p from the studentized range with k groups and infinite df at q·√2
    ranks = dict(zip(levels, ss.rankdata(ROUNDING, axis=1).mean(0), strict=True))
    n, k = ROUNDING.shape
    for r in res.rows:
        q = abs(ranks[r.a] - ranks[r.b]) / np.sqrt(k * (k + 1) / (6 * n))
        assert r.p == pytest.approx(ss.studentized_range.sf(q * np.sqrt(2), k, np.inf), abs=1e-6)
    m = res.matrix
    assert m["Round Out"]["Wide Angle"] == m["Wide Angle"]["Round Out"] < 0.05
    assert m["Round Out"]["Round Out"] == 1.0
    con = st.friedman_posthoc(long(ROUNDING, levels), "y", "cond", "subject", "conover", p_adjust="holm")
    assert con.method == "conover" and all(0 <= r.p <= 1 for r in con.rows)
    json.dumps(dataclasses.asdict(con))
    with pytest.raises(ValueError):
        st.friedman_posthoc(long(ROUNDING, levels), "y", "cond", "subject", "dunn")


ITEMS = pd.DataFrame(
    {
        "q1": [4, 5, 3, 2, 5, 4, 3, 1],
        "q2": [3, 5, 4, 2, 4, 4, 2, 2],
        "q3": [2, 1, 3, 4, 1, 2, 4, 5],  # negatively keyed
        "q4": [4, 4, 3, 1, 5, 5, 3, 2],
    }
)


def test_reverse_code_and_cronbach():
    rc = st.reverse_code(ITEMS, ["q3"], 1, 5)
    assert rc["q3"].tolist() == [4, 5, 3, 2, 5, 4, 2, 1] and ITEMS["q3"].iloc[0] == 2  # copy, not in place
    assert rc[["q1", "q2", "q4"]].equals(ITEMS[["q1", "q2", "q4"]])
    k = 4
    by_hand = k / (k - 1) * (1 - rc.var(ddof=1).sum() / rc.sum(axis=1).var(ddof=1))
    assert st.cronbach_alpha(rc) == pytest.approx(by_hand)
    assert st.cronbach_alpha(ITEMS) < st.cronbach_alpha(rc)
    res = st.cronbach_alpha_ci(rc)
    assert res.ci_low < res.alpha < res.ci_high <= 1 and (res.k, res.n) == (4, 8)
    assert res.report().startswith("α = .")
    with pytest.raises(KeyError):
        st.reverse_code(ITEMS, ["q9"], 1, 5)


def simulated(n_subj: int = 24, n_trials: int = 8, effect: float = 1.0, seed: int = 5) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n_subj):
        icpt, slope = rng.normal(0, 1.0), rng.normal(0, 0.3)
        for cond in ("baseline", "assist"):
            x = 1.0 if cond == "assist" else 0.0
            for _ in range(n_trials):
                rows.append((f"p{s:02d}", cond, 3 + icpt + (effect + slope) * x + rng.normal(0, 0.5)))
    return pd.DataFrame(rows, columns=["participant", "condition", "y"])


def test_mixed_model_recovers_effect():
    data = simulated()
    res = st.mixed_model(data, "y ~ C(condition, Treatment('baseline'))", "participant")
    assert res.reml and res.n_obs == 24 * 16 and res.n_groups == 24
    terms = [f.term for f in res.fixed]
    assert terms[0] == "Intercept" and len(terms) == 2
    eff = res.fixed[1]
    assert (
        abs(eff.estimate - 1.0) < 3 * eff.se
        and eff.p < 0.001
        and eff.t == pytest.approx(eff.estimate / eff.se)
    )
    assert eff.ci_low < eff.estimate < eff.ci_high
    assert res.stars[eff.term] == "***" and all(t in res.report() for t in terms)
    assert list(res.to_frame().columns) == ["estimate", "se", "t", "p", "ci_low", "ci_high"]
    assert res == st.mixed_model(data, "y ~ C(condition, Treatment('baseline'))", "participant")
    json.dumps(dataclasses.asdict(res))


def test_mixed_model_random_slopes():
    data = simulated(seed=6)
    res = st.mixed_model(data, "y ~ condition", "participant", re_formula="~condition")
    assert res.re_formula == "~condition" and len(res.re_variances) == 2
    eff = next(f for f in res.fixed if f.term != "Intercept")
    # condition is coded alphabetically: assist is the reference, so the effect is -1
    assert abs(eff.estimate + 1.0) < 3 * eff.se and eff.p < 0.001


def test_rm_anova_huynh_feldt_rule_bushtucker():
    # the same SPSS output (Field 2009): Mauchly rejects (p = .047), so the thesis's rule corrects
    # by Huynh–Feldt (eps .666): F(2.00, 13.98) = 3.79, p = .048, significant where GG's p = .063 is not
    res = st.rm_anova(long(BUSHTUCKER), "y", "cond", "subject", sphericity="hf")
    assert res.corrected and res.eps == pytest.approx(0.666, abs=5e-4)
    assert res.p_used == pytest.approx(0.048, abs=5e-4) and res.stars == "*"
    assert res.report().startswith("F(2.00, 13.98) = 3.79, p = .048") and res.report().endswith(
        "(Huynh–Feldt)"
    )
    none = st.rm_anova(long(BUSHTUCKER), "y", "cond", "subject", sphericity="none")
    assert not none.corrected and none.p_used == pytest.approx(0.026, abs=5e-4)
    assert st.rm_anova(long(BUSHTUCKER), "y", "cond", "subject").sphericity == "gg"  # the default
    with pytest.raises(ValueError, match="sphericity must be one of gg, hf, none"):
        st.rm_anova(long(BUSHTUCKER), "y", "cond", "subject", sphericity="lb")
    # where Mauchly does not reject, no rule corrects
    sleep = st.rm_anova(long(np.c_[SLEEP1, SLEEP2]), "y", "cond", "subject", sphericity="hf")
    assert not sleep.corrected and sleep.p_used == sleep.p


def test_friedman_tukey_kramer_on_ranks():
    rng = np.random.default_rng(3)
    y = rng.normal(size=(15, 4)) + [0.0, 0.2, 1.0, 2.0]
    data = long(y, ["a", "b", "c", "d"])
    rows = st.friedman_tukey_kramer(data, "y", "cond", "subject")
    assert [(r.a, r.b) for r in rows] == [
        ("a", "b"),
        ("a", "c"),
        ("a", "d"),
        ("b", "c"),
        ("b", "d"),
        ("c", "d"),
    ]
    ranks = ss.rankdata(y, axis=1).mean(axis=0)
    assert rows[2].diff == pytest.approx(ranks[3] - ranks[0])
    # no ties: sigma² = k(k+1)/12, and the p values equal the Nemenyi test's (scikit-posthocs)
    assert rows[0].se == pytest.approx(np.sqrt(2 * (4 * 5 / 12) / 15))
    nem = st.friedman_posthoc(data, "y", "cond", "subject").matrix
    for r in rows:
        assert r.p == pytest.approx(nem[r.a][r.b], abs=2e-3), (r.a, r.b)
    assert rows[2].p < 0.001 and rows[0].p > 0.2  # a far from d, near b
    # ties within a subject take the mean rank and shrink sigma²
    tied = long(np.array([[1.0, 1.0, 2.0, 3.0]] * 6), ["a", "b", "c", "d"])
    t = st.friedman_tukey_kramer(tied, "y", "cond", "subject")
    assert t[0].diff == 0 and t[0].p == pytest.approx(1.0) and t[0].se < np.sqrt(2 * (20 / 12) / 6)
