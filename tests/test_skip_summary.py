"""The test run's last line names what was skipped and what each kind needs to run."""

from __future__ import annotations

from types import SimpleNamespace

from tests.conftest import AV2_REFERENCE, pytest_terminal_summary


def test_skips_are_counted_by_kind_with_how_to_run_them() -> None:
    reasons = ["Skipped: could not import 'av2.map.map_api': No module named 'av2'"] * 3 + [
        "Skipped: no CUDA device", "Skipped: no CUDA device", "Skipped: mallopt is glibc's"]
    lines: list[str] = []
    reporter = SimpleNamespace(stats={"skipped": [SimpleNamespace(longrepr=("f.py", 1, r)) for r in reasons]},
                               write_line=lines.append)
    pytest_terminal_summary(reporter)  # type: ignore[arg-type]
    assert lines == [f"skipped: 3 av2 reference tests (need {AV2_REFERENCE}); 2 CUDA tests (need a machine "
                     "with a CUDA GPU); 1 other (mallopt is glibc's)"]
    lines.clear()
    pytest_terminal_summary(SimpleNamespace(stats={}, write_line=lines.append))  # type: ignore[arg-type]
    assert lines == []
