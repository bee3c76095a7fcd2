import numpy as np
import pytest

from estimation.errors import FileError
from estimation.record import Record, RecordError


def _rec(n=1000, fs=100.0):
    t = np.arange(n) / fs
    return Record(t, np.sin(t), np.cos(t), 0.33, {"note": "test"})


def test_npz_roundtrip_with_sidecar(tmp_path):
    rec = _rec()
    path = rec.save(tmp_path / "r.npz")
    assert (tmp_path / "r.json").exists()
    with np.load(path) as f:
        assert set(f.files) == {"t", "u", "y", "period"}
    back = Record.load(path)
    np.testing.assert_array_equal(back.u, rec.u)
    assert back.period == 0.33 and back.metadata == {"note": "test"}
    assert back.fs == pytest.approx(100.0)


def test_csv_needs_period(tmp_path):
    rec = _rec(50)
    p = tmp_path / "r.csv"
    np.savetxt(p, np.c_[rec.t, rec.u, rec.y], delimiter=",", header="t,u,y", comments="")
    with pytest.raises(FileError, match="needs the period"):
        Record.load(p)
    back = Record.load(p, period=0.33)
    np.testing.assert_allclose(back.y, rec.y, rtol=1e-15)


@pytest.mark.parametrize("change, msg", [
    (dict(u=np.r_[np.nan, np.zeros(9)]), "u has 1 NaN/inf"),
    (dict(y=np.zeros(9)), "lengths differ"),
    (dict(t=np.r_[0.0, 0.2, 0.1, np.arange(3, 10) / 10]), "time runs backwards at index 2"),
    (dict(t=np.r_[np.arange(9) / 10, 1.55]), "not uniform"),
    (dict(y=np.r_[np.nan, np.zeros(9)]), "y has 1 NaN/inf values, first at index 0"),
    (dict(period=-1.0), "period=-1 must be > 0"),
])
def test_bad_records_are_refused(change, msg):
    kw = dict(t=np.arange(10) / 10, u=np.zeros(10), y=np.zeros(10), period=0.33)
    kw.update(change)
    with pytest.raises(RecordError, match=msg):
        Record(**kw)


def test_load_refuses_files_that_are_not_records(tmp_path):
    with pytest.raises(FileError, match="no such record file"):
        Record.load(tmp_path / "missing.npz")
    (tmp_path / "r.txt").write_text("t,u,y\n0,0,0\n")
    with pytest.raises(FileError, match="a record is a .npz or a .csv file"):
        Record.load(tmp_path / "r.txt")
    np.savez(tmp_path / "partial.npz", t=np.arange(3.0), u=np.zeros(3))
    with pytest.raises(FileError, match=r"lacks keys \['period', 'y'\]"):
        Record.load(tmp_path / "partial.npz")
    (tmp_path / "cols.csv").write_text("time,force,height\n0,0,0\n0.1,0,0\n")
    with pytest.raises(FileError, match="header row with columns t,u,y"):
        Record.load(tmp_path / "cols.csv", period=0.33)
    (tmp_path / "head.csv").write_text("t,u,y\n")
    with pytest.raises(FileError, match="no data rows"):
        Record.load(tmp_path / "head.csv", period=0.33)
    (tmp_path / "text.csv").write_text("t,u,y\n0,0,0\n0.1,abc,0\n")
    with pytest.raises(FileError, match="rows of numbers under the header t,u,y"):
        Record.load(tmp_path / "text.csv", period=0.33)
    path = _rec().save(tmp_path / "r.npz")
    with pytest.raises(FileError, match="recorded with period 0.33 s, not the 0.5 s"):
        Record.load(path, period=0.5)


def test_checks_for_the_estimator():
    rec = _rec(1000, fs=100.0)
    with pytest.raises(RecordError, match="too low for n_harmonics=31"):
        rec.check_for(n_harmonics=31, band_hz=5.0)  # 15 / 0.33 + 5 Hz > 50 Hz Nyquist
    short = _rec(50, fs=100.0)
    with pytest.raises(RecordError, match="shorter than two periods"):
        short.check_for(n_harmonics=3, band_hz=1.0)


def test_the_records_kind_is_a_typed_field(tmp_path):
    # a steady experiment's blocks are Record.steady; a typo'd metadata key used to be
    # ignored, silently turning a steady record into a transient one
    from estimation.record import SteadyWindows

    kw = dict(t=np.arange(100) / 10, u=np.zeros(100), y=np.zeros(100), period=0.33)
    assert Record(**kw).kind == "transient"
    rec = Record(**kw, metadata={"steady_windows_s": [[1.0, 4.3]], "note": "x"})
    assert rec.kind == "steady" and rec.steady == SteadyWindows(((1.0, 4.3),), (0,))
    assert rec.metadata == {"note": "x"}
    back = Record.load(rec.save(tmp_path / "r.npz"))
    assert back.steady == rec.steady and back.metadata == {"note": "x"}
    with pytest.raises(RecordError, match=r"metadata keys \['steady_window_s'\] are not read"):
        Record(**kw, metadata={"steady_window_s": [[1.0, 4.3]]})
    with pytest.raises(RecordError, match="must be non-empty .* with start_s < stop_s"):
        SteadyWindows(((2.0, 1.0),), (0,))
    with pytest.raises(RecordError, match="1 realisations given for 2 steady windows"):
        SteadyWindows(((0.0, 1.0), (1.0, 2.0)), (0,))
