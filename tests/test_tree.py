"""The tree's shape: one job per file, so no source file grows past the limit."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("locmap", "slam", "rssi", "mapping", "traversability")
MAX_LINES = 700


def test_no_source_file_over_the_line_limit():
    long = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            n = len(path.read_text(encoding="utf-8").splitlines())
            if n > MAX_LINES:
                long[str(path.relative_to(ROOT))] = n
    assert long == {}, f"split these along their seams (at most {MAX_LINES} lines): {long}"


def test_no_benchmark_scripts_outside_the_packages():
    """``locmap bench`` is the only runner: no top-level benchmark scripts."""
    assert not (ROOT / "benchmarks").exists()
