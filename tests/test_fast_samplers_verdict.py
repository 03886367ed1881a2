"""The fast-samplers table's first note: ADM's learned estimator against the anchored prior at ADM's NFE,
stated from the table's own measured rows (K=6, K=1 and, where the prior wins, the two spreads)."""

from __future__ import annotations

from admbench.reports.fast_samplers import estimator_verdict


def _rows(adm_fde: float, prior_fde: float) -> list[dict]:
    return [
        {"method": "ADM", "nfe": 5, "minFDE": adm_fde, "minFDE@1": 7.2, "diversity_m": 6.4},
        {"method": "anchored prior (6-means)", "nfe": 1, "minFDE": 1.0, "minFDE@1": 1.0, "diversity_m": 99.0},
        {"method": "anchored prior (6-means)", "nfe": 5, "minFDE": prior_fde, "minFDE@1": 12.0, "diversity_m": 9.1},
    ]


def test_prior_better_at_k6_names_the_spreads_and_k1() -> None:
    text = estimator_verdict(_rows(4.38, 3.48), 5)
    assert text is not None
    assert "minFDE 4.380 against 3.480 m" in text and "the anchored prior is better at K=6" in text
    assert "9.10 m apart" in text and "6.40 m" in text  # the NFE-5 row's spread, not the NFE-1 row's
    assert "7.200 m against 12.000 m" in text and "ADM is better there" in text


def test_adm_better_at_k6_says_so_without_spreads() -> None:
    text = estimator_verdict(_rows(3.0, 3.48), 5)
    assert text is not None and "ADM is at least as good at K=6" in text and "apart" not in text


def test_no_verdict_without_both_rows() -> None:
    assert estimator_verdict(_rows(3.0, 3.48)[:1], 5) is None
    assert estimator_verdict(_rows(3.0, 3.48), 2) is None  # no anchored row at ADM's NFE
