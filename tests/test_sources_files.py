"""ReCon HDF5 files and GO Stanford folders, written with the project's writers."""

from __future__ import annotations

import io
import pickle

import h5py
import numpy as np
import pytest
from PIL import Image
from test_sources_logs import FlatFrames, level_of, route_pose

from lcvn_bench.errors import SourceError
from lcvn_bench.ingest.pipeline import ingest_recording
from lcvn_bench.rawformats.go_stanford import write_go_stanford_folder
from lcvn_bench.rawformats.recon import write_not_hdf5, write_recon_hdf5
from lcvn_bench.rawformats.ros import encode_jpeg
from lcvn_bench.streams.config import IngestConfig


def _rows(n=88):
    t = np.arange(n) * 0.25
    p = np.array([route_pose(x) for x in t])
    return p[:, :2], p[:, 2]


def _grey(jpeg):
    return float(np.asarray(Image.open(io.BytesIO(jpeg)).convert("L")).mean())


def test_recon_rows_extra_groups_and_synthetic_4hz(tmp_path):
    xy, yaw = _rows()
    pos = np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)
    f = write_recon_hdf5(
        tmp_path / "recon_release" / "jackal_2019-08-06-14-12-43_19_r00.hdf5",
        FlatFrames(len(xy), 160, 120),
        pos,
        yaw,
        yaw_2d=True,
    )
    with h5py.File(f) as h:
        assert "collision" in h and "gps" in h and h["jackal/yaw"].shape == (len(xy), 1)
    trajs, rep = ingest_recording(f, "recon")
    assert [t.traj_id for t in trajs][:2] == [
        "jackal_2019-08-06-14-12-43_19_r00",
        "jackal_2019-08-06-14-12-43_19_r00_1",
    ]
    for t in trajs:
        k = t.t_ns // 250_000_000  # synthetic times: row k at k / 4 Hz
        assert np.array_equal(t.t_ns, k * 250_000_000)
        assert np.allclose(t.xy_m, xy[k]) and np.allclose(t.yaw_rad, yaw[k])
        assert np.allclose([_grey(j) for j in t.frames_jpeg], [level_of(i) for i in k], atol=2)
    # the paper's backward filter is applied to ReCon by default: the reverse stretch is cut
    assert rep.cut_steps.get("backwards", 0) > 0
    whole, _ = ingest_recording(f, "recon", IngestConfig(recon_backward_filter=False))
    assert len(whole) == 1 and len(whole[0]) == len(xy)  # reference: the whole file, one trajectory


def test_recon_nul_padding_and_frames_at_output_size_kept(tmp_path):
    xy, yaw = _rows(20)
    jpegs = [encode_jpeg(FlatFrames(20, 160, 120)[i]) for i in range(20)]
    f = write_recon_hdf5(
        tmp_path / "recon_release" / "jackal_a_1_r00.hdf5",
        jpegs,
        np.c_[xy, np.zeros(20)],
        yaw,
        extra_groups=False,
    )
    trajs, _ = ingest_recording(f, "recon")
    k = trajs[0].t_ns // 250_000_000
    assert trajs[0].frames_jpeg == [jpegs[i] for i in k]  # NUL padding stripped, bytes unchanged


def test_recon_nan_pose_and_corrupt_row(tmp_path):
    xy, yaw = _rows(40)
    xy[10] = np.nan
    jpegs = [encode_jpeg(FlatFrames(40, 160, 120)[i]) for i in range(40)]
    jpegs[25] = jpegs[25][: len(jpegs[25]) // 3]
    f = write_recon_hdf5(
        tmp_path / "recon_release" / "jackal_b_1_r00.hdf5",
        jpegs,
        np.c_[xy, np.zeros(40)],
        yaw,
        extra_groups=False,
    )
    trajs, rep = ingest_recording(f, "recon", IngestConfig(recon_backward_filter=False))
    assert rep.dropped_frames["nan_pose"] == 1 and rep.dropped_frames["corrupt_jpeg"] == 1
    assert [(int(t.t_ns[0]) // 250_000_000, len(t)) for t in trajs] == [(0, 10), (11, 14), (26, 14)]


def test_recon_not_hdf5_is_reported(tmp_path):
    bad = write_not_hdf5(tmp_path / "recon_release" / "jackal_broken_r00.hdf5")
    with pytest.raises(SourceError, match="not an HDF5 file"):
        ingest_recording(bad, "recon")


def test_go_stanford_yaw_t1_and_ids(tmp_path):
    xy, yaw = _rows(60)
    folder = write_go_stanford_folder(
        tmp_path / "no29vc_35", FlatFrames(60, 160, 120), xy, yaw, yaw_shape_t1=True
    )
    trajs, rep = ingest_recording(folder, "go_stanford")
    assert trajs[0].traj_id == "no29vc_35" and trajs[0].step_scale_m == 0.12
    for t in trajs:
        k = t.t_ns // 250_000_000
        assert np.allclose(t.xy_m, xy[k]) and np.allclose(t.yaw_rad, yaw[k])
    assert rep.frames + sum(rep.dropped_frames.values()) == 60


def test_go_stanford_missing_pickle_is_reported(tmp_path):
    xy, yaw = _rows(10)
    folder = write_go_stanford_folder(
        tmp_path / "sim22h_0", FlatFrames(10, 160, 120), xy, yaw, omit_pickle=True
    )
    with pytest.raises(SourceError, match=r"no traj_data\.pkl"):
        ingest_recording(folder, "go_stanford")


class _Evil:
    def __reduce__(self):
        return (print, ("pwned",))


def test_go_stanford_pickle_goes_through_the_restricted_unpickler(tmp_path):
    xy, yaw = _rows(12)
    folder = write_go_stanford_folder(tmp_path / "no3vc_1", FlatFrames(12, 160, 120), xy, yaw)
    data = {"position": xy, "yaw": yaw.astype(np.float32)}  # float32 arrays load fine
    (folder / "traj_data.pkl").write_bytes(pickle.dumps(data, protocol=2))
    trajs, _ = ingest_recording(folder, "go_stanford")
    assert np.allclose(trajs[0].yaw_rad, yaw[: len(trajs[0])], atol=1e-6)
    (folder / "traj_data.pkl").write_bytes(pickle.dumps(_Evil()))
    with pytest.raises(
        SourceError, match=r"traj_data\.pkl: refusing to load pickle global 'builtins\.print'"
    ):
        ingest_recording(folder, "go_stanford")
