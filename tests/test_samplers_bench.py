"""`admbench bench samplers`: every spec timed the same number of interleaved calls, ratios to the first."""

from __future__ import annotations

import pytest

from admbench.bench.samplers import run_sampler_bench
from admbench.errors import AdmbenchError

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_sampler_bench_times_each_spec_and_reports_ratios() -> None:
    out = run_sampler_bench(("ddim-5", "dpmsolver++-5", "adm-5"), hidden=16, actors=6, lanes=20, rounds=3,
                            warmup=1)
    res = out["results"]
    assert list(res) == ["ddim-5", "dpmsolver++-5", "adm-5"] and res["ddim-5"]["ratio_to_first"] == 1.0
    assert all(r["calls"] == 3 and r["median_ms"] > 0 and r["p90_ms"] >= r["min_ms"] for r in res.values())
    assert len(out["load_avg"]) == 2
    with pytest.raises(AdmbenchError, match="NAME-STEPS"):
        run_sampler_bench(("euler-5",), hidden=16, actors=6, lanes=20, rounds=1, warmup=0)
