"""The CLI's plain help, --version and lazy imports (start-up of keys/info/--help)."""

import subprocess
import sys
from pathlib import Path

import pytest

import sphlab
from sphlab.cli import main

SUBCOMMANDS = ("run", "info", "snapshot", "export", "scenarios", "keys")


def test_version_from_package_metadata(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out == f"sphlab {version('sphlab')}" == f"sphlab {sphlab.__version__}"




@pytest.mark.parametrize("command", ["", *SUBCOMMANDS])
def test_help_is_plain_text(command, capsys):
    argv = [command, "--help"] if command else ["--help"]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith("usage: sphlab")
    for markup in ("``", ":func:", ":class:", ":meth:", ".. "):
        assert markup not in text, f"{markup!r} in sphlab {command} --help"


def test_top_level_help_lists_every_command(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert f"\n    {name}" in text


def _modules_loaded_by(args: list[str]) -> set[str]:
    """Run ``sphlab ARGS`` in a fresh interpreter and return the heavy modules it loaded."""
    code = ("import sys\nfrom sphlab.cli import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "heavy = ('numba', 'xarray', 'pandas', 'matplotlib', 'scipy', 'llvmlite')\n"
            "print('LOADED:', *(m for m in heavy if m in sys.modules), file=sys.stderr)")
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True,
                          text=True, check=True)
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith("LOADED:"), proc.stderr
    return set(line.split()[1:])


@pytest.mark.parametrize("args", [["--help"], ["--version"], ["keys"], ["scenarios"],
                                  ["run", "--help"]])
def test_light_commands_do_not_load_numba_or_xarray(args):
    assert _modules_loaded_by(args) == set()


def test_info_does_not_load_numba_or_xarray(tmp_path):
    out = tmp_path / "run.nc"
    sphlab.simulate(sphlab.load_config(None, ["particles.n_particles=100",
                                              "time.t_end=0.005"]), out)
    assert _modules_loaded_by(["info", str(out)]) == set()


def test_the_check_itself_sees_heavy_imports(tmp_path):
    # snapshot plots with matplotlib and opens the record with xarray
    out = tmp_path / "run.nc"
    sphlab.simulate(sphlab.load_config(None, ["particles.n_particles=100",
                                              "time.t_end=0.005"]), out)
    loaded = _modules_loaded_by(["snapshot", str(out), "-o", str(tmp_path / "s.png")])
    assert {"xarray", "matplotlib"} <= loaded
    assert Path(tmp_path / "s.png").exists()
