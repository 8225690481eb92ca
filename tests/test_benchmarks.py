"""benchmarks/profile_step.py times the phases of the real time loop: each phase that
the loop calls is timed (a renamed or dropped call would leave a phase at zero), and the
phases add up to no more than the loop."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

profile_step = pytest.importorskip("profile_step")


def test_every_phase_of_the_loop_is_timed():
    cfg, s = profile_step.bench_step.warmed_state(400, 0.01)
    phases, loop = profile_step.profile(cfg, s, 20, 1)
    assert set(phases) == set(profile_step.PHASES)
    assert all(v > 0 for v in phases.values()), phases
    assert sum(phases.values()) < loop


def test_the_loop_and_the_threads_are_restored_after_a_profile():
    import numba

    from sphlab import simulation

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs two numba threads")
    threads = numba.get_num_threads()
    numba.set_num_threads(1)

    before = {n: getattr(simulation, n) for n in ("NeighborSearch", "_reorder",
                                                   "_density_check", "pair_forces",
                                                   "_energy_check")}
    cfg, s = profile_step.bench_step.warmed_state(400, 0.01)
    try:
        profile_step.profile(cfg, s, 5, 2)
        assert numba.get_num_threads() == 1
    finally:
        numba.set_num_threads(threads)
    assert {n: getattr(simulation, n) for n in before} == before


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
