"""The side-by-side benchmark's bookkeeping (benchmarks/compare.py), with stand-in cases: no
code is timed here."""
import pytest


def test_rounds_interleave_the_cases_and_pair_each_round(compare):
    order = []
    # round k: the host slows everything by the same factor, so each round's own ratio is exact
    slow = iter([1.0, 1.0, 2.0, 2.0, 1.5, 1.5])

    def case(code, ns):
        def run():
            order.append(code)
            return {"code": code, "ns": ns * next(slow)}
        return run

    rows = compare.run_rounds([case("sinterdem linear", 50.0), case(compare.REFERENCE, 200.0)], 3)
    assert order == ["sinterdem linear", compare.REFERENCE] * 3
    ours, ref = rows
    assert ours["rounds"] == [50.0, 100.0, 75.0]
    assert ours["ns"] == 75.0
    assert ref["ns"] == 300.0
    # the ratio of the medians is the same here; the rounds' own ratios are all 4
    assert ours["ratio_paired"] == pytest.approx(4.0)
    assert ref["ratio_paired"] == pytest.approx(1.0)


def test_a_failed_run_is_left_out_of_the_median_and_the_pairs(compare):
    times = iter([{"ns": 10.0}, {"ns": None, "error": "peer missing"}, {"ns": 30.0}])
    ref_times = iter([40.0, 80.0, 60.0])
    rows = compare.run_rounds([
        lambda: {"code": "sinterdem linear", **next(times)},
        lambda: {"code": compare.REFERENCE, "ns": next(ref_times)},
    ], 3)
    ours = rows[0]
    assert ours["rounds"] == [10.0, None, 30.0]
    assert ours["ns"] == 20.0
    assert ours["ratio_paired"] == pytest.approx(3.0)  # median of 4 and 2


def test_without_the_reference_there_is_no_paired_ratio(compare):
    rows = compare.run_rounds([lambda: {"code": "sinterdem linear", "ns": 5.0}], 2)
    assert rows[0]["ns"] == 5.0 and "ratio_paired" not in rows[0]
