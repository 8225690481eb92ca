"""benchmarks/profile_step.py times the phases of the real time loop: each phase that
the loop calls is timed (a renamed or dropped call would leave a phase at zero), and the
phases add up to no more than the loop."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import profile_step  # noqa: E402


def test_every_phase_of_the_loop_is_timed():
    cfg, s = profile_step.bench_step.warmed_state(400, 0.01)
    phases, loop = profile_step.profile(cfg, s, 20, 1)
    assert set(phases) == {*profile_step.PHASES, profile_step.OWN}
    assert all(phases[p] > 0 for p in profile_step.PHASES), phases
    assert phases[profile_step.OWN] > 0  # the loop does more than its timed calls
    assert sum(phases.values()) == pytest.approx(loop, rel=1e-9)


def test_the_loop_and_the_threads_are_restored_after_a_profile():
    import numba

    from sphlab import simulation

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs two numba threads")
    threads = numba.get_num_threads()
    numba.set_num_threads(1)

    before = {n: getattr(simulation, n) for n in profile_step.PATCHED}
    cfg, s = profile_step.bench_step.warmed_state(400, 0.01)
    try:
        profile_step.profile(cfg, s, 5, 2)
        assert numba.get_num_threads() == 1
    finally:
        numba.set_num_threads(threads)
    assert {n: getattr(simulation, n) for n in before} == before


def test_the_loop_is_restored_when_a_phase_fails(monkeypatch):
    from sphlab import simulation

    before = {n: getattr(simulation, n) for n in profile_step.PATCHED}

    def broken(*args):
        raise RuntimeError("a failing kernel")

    cfg, s = profile_step.bench_step.warmed_state(400, 0.01)
    monkeypatch.setattr(simulation, "pair_forces", broken)
    before["pair_forces"] = broken
    with pytest.raises(RuntimeError, match="a failing kernel"):
        profile_step.profile(cfg, s, 5, 1)
    assert {n: getattr(simulation, n) for n in profile_step.PATCHED} == before


def test_the_profile_writes_its_table(tmp_path, capsys):
    assert profile_step.main(["--size", "400", "--steps", "10", "--rounds", "1",
                              "--threads", "1", "--warm-time", "0.01",
                              "--out", str(tmp_path)]) == 0
    (table,) = tmp_path.glob("step_profile_*.md")
    text = table.read_text()
    assert "CPU: **" in text and "| **step** |" in text and "| forces |" in text


@pytest.mark.parametrize("args, words", [(["--size", "5"], "--size: got 5"),
                                         (["--threads", "0"], "--threads: got [0]")])
def test_bad_arguments_are_named(args, words, capsys):
    with pytest.raises(SystemExit) as exc:
        profile_step.main(args)
    assert exc.value.code == 2 and words in capsys.readouterr().err
