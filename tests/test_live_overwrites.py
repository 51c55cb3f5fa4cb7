"""Overwrites (issue 8, item 6): no command replaces a recording; two recorders choosing the same
name get distinct files (exclusive creation, suffix -1, -2, ...); outputs follow the umask."""
from __future__ import annotations

import os
import stat

import pytest
from click.testing import CliRunner

from station.cli import cli as standalone_cli
from station.cli import main
from station.errors import RecordingError
from station.io import results as results_io
from station.io.presets import load_preset
from station.io.recording import RecordingWriter, read_recording


@pytest.fixture
def recording(tmp_path):
    out = tmp_path / "rec.mcap"
    result = CliRunner().invoke(standalone_cli, ["simulate", "--physics", "linear", "--seconds", "20",
                                                 "-o", str(out)])
    assert result.exit_code == 0, result.output
    return out


def _refused(capsys, argv, *words):
    """`station ARGV` as the console entry point runs it exits 2 with one error line holding words."""
    code = main(list(argv))
    out, err = capsys.readouterr()
    assert code == 2, err
    assert "Traceback" not in out + err
    [line] = [l for l in err.splitlines() if l.startswith("error:")]
    for w in words:
        assert w in line, line
    return line


@pytest.mark.parametrize("target", ["self", "other"])
def test_replay_never_saves_rerun_data_over_a_recording(recording, tmp_path, target, capsys):
    other = tmp_path / "other.mcap"
    with RecordingWriter(other, load_preset("beaver")) as w:
        w.write(0.0, 0.05, [0.0] * 5 + [-9.81])
    victim = recording if target == "self" else other
    before = victim.read_bytes()
    _refused(capsys, ["replay", str(recording), "--rerun", "save", "--rerun-target", str(victim)],
             str(victim), "recording")
    assert victim.read_bytes() == before


@pytest.mark.parametrize("which", ["recording", "live fits"])
def test_replay_never_writes_its_fits_over_the_recording_or_the_live_fits(recording, which, capsys):
    live_fits = results_io.fits_path(recording)
    results_io.write_fits(live_fits, [])
    victim = recording if which == "recording" else live_fits
    before = victim.read_bytes()
    _refused(capsys, ["replay", str(recording), "--rerun", "off", "--fits-out", str(victim)], str(victim))
    assert victim.read_bytes() == before


def test_record_never_saves_rerun_data_over_a_recording(recording, tmp_path, capsys):
    before = recording.read_bytes()
    _refused(capsys, ["record", "--port", "sim://beaver?speed=max&seconds=5", "--out", str(tmp_path / "new.mcap"),
                      "--rerun", "save", "--rerun-target", str(recording)], str(recording), "recording")
    assert recording.read_bytes() == before
    assert not (tmp_path / "new.mcap").exists()


def test_write_fits_never_replaces_a_recording(recording):
    before = recording.read_bytes()
    with pytest.raises(RecordingError, match="recording"):
        results_io.write_fits(recording, [])
    assert recording.read_bytes() == before


def test_two_recorders_choosing_the_same_name_get_distinct_files(tmp_path, monkeypatch):
    """The name check and the creation race: the other recorder creates the file in between."""
    import station.cli.live as live_cli
    monkeypatch.chdir(tmp_path)
    taken: list = []
    real = live_cli.default_out

    def racing(load_condition, *a, **k):
        path = real(load_condition, *a, **k)
        path.parent.mkdir(parents=True, exist_ok=True)
        with RecordingWriter(path, load_preset("beaver"), {"load_condition": "other"}) as w:
            w.write(0.0, 0.05, [0.0] * 5 + [-9.81])
        taken.append((path, path.read_bytes()))
        return path

    monkeypatch.setattr(live_cli, "default_out", racing)
    result = CliRunner().invoke(standalone_cli, ["record", "--port", "sim://beaver?speed=max&seconds=5",
                                                 "--seconds", "4", "--load-condition", "A", "--rerun", "off"])
    assert result.exit_code == 0, result.output + result.stderr
    [(first, first_bytes)] = taken
    assert first.read_bytes() == first_bytes                      # the other recorder's file is untouched
    second = first.with_name(f"{first.stem}-1.mcap")
    assert read_recording(second).metadata["station.recording"]["load_condition"] == "A"
    assert str(second) in result.stderr


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_fits_and_recordings_follow_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        fits = results_io.write_fits(tmp_path / "x.mcap.fits.json", [])
        rec = tmp_path / "y.mcap"
        with RecordingWriter(rec, load_preset("beaver")) as w:
            w.write(0.0, 0.05, [0.0] * 5 + [-9.81])
    finally:
        os.umask(old)
    want = 0o666 & ~umask
    assert stat.S_IMODE(fits.stat().st_mode) == want
    assert stat.S_IMODE(rec.stat().st_mode) == want
