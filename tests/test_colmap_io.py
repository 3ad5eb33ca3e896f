"""COLMAP reading through pycolmap, on the real models in ../shared/datasets."""

import shutil

import numpy as np
import pycolmap
import pytest
from conftest import dataset

from thermal_twin.thermal_addon.base.errors import InputError
from thermal_twin.thermal_addon.io.colmap import mean_reprojection_error, read_model

CASTLE = ("colmap_sceaux_castle",)


@pytest.mark.parametrize("variant", ["bin", "txt", "not_shared_txt"])
def test_castle_reads_like_pycolmap(variant):
    path = dataset(*CASTLE, variant)
    model = read_model(path)
    ref = pycolmap.Reconstruction(str(path))
    assert len(model.images) == ref.num_reg_images() == 11
    assert len(model.points) == ref.num_points3D()
    for iid, image in model.images.items():
        pose = ref.images[iid].cam_from_world()
        assert np.allclose(image.cam_from_world.rotation, pose.rotation.matrix(), atol=1e-15)
        assert np.allclose(image.cam_from_world.translation, pose.translation, atol=1e-15)
        projected = np.array([ref.cameras[image.camera_id].img_from_cam(pose * ref.points3D[p].xyz)
                              for p in image.point3d_ids[:50]])
        from thermal_twin.thermal_addon.io.colmap import project_points

        index = {pid: i for i, pid in enumerate(model.points.ids)}
        rows = [index[p] for p in image.point3d_ids[:50]]
        assert np.max(np.abs(project_points(model, image, model.points.xyz[rows]) - projected)) <= 1e-6
    assert mean_reprojection_error(model) == pytest.approx(ref.compute_mean_reprojection_error(), rel=1e-3)
    for iid, image in model.images.items():  # only observations are kept, with their keypoint index
        ref_image = ref.images[iid]
        assert len(image.point3d_ids) == ref_image.num_points3D and image.num_points2d == ref_image.num_points2D()
        k = image.point2d_idx[len(image.point2d_idx) // 2]
        assert np.allclose(image.points2d[image.rows_of([k])[0]], ref_image.points2D[int(k)].xy)


def _assert_same_model(b, t, atol, rtol_intrinsics):
    assert b.images.keys() == t.images.keys()
    for iid in b.images:
        assert np.allclose(b.images[iid].cam_from_world.matrix(), t.images[iid].cam_from_world.matrix(), atol=atol)
    for cid in b.cameras:
        assert b.cameras[cid].model == t.cameras[cid].model
        assert np.allclose(b.cameras[cid].params, t.cameras[cid].params, rtol=rtol_intrinsics, atol=0)


def test_bin_and_full_precision_txt_agree(tmp_path):
    """pycolmap writes text with full precision; our reading of both must agree to 1e-9."""
    b = read_model(dataset(*CASTLE, "bin"))
    pycolmap.Reconstruction(str(dataset(*CASTLE, "bin"))).write_text(str(tmp_path))
    t = read_model(tmp_path)
    assert b.format == "binary" and t.format == "text"
    _assert_same_model(b, t, atol=1e-9, rtol_intrinsics=0)
    order_b, order_t = np.argsort(b.points.ids), np.argsort(t.points.ids)
    assert np.allclose(b.points.xyz[order_b], t.points.xyz[order_t], atol=1e-9)


def test_bin_and_dataset_txt_agree():
    """The dataset's txt/ was written with 6 significant digits, so it agrees to that precision."""
    b = read_model(dataset(*CASTLE, "bin"))
    t = read_model(dataset(*CASTLE, "txt"))
    _assert_same_model(b, t, atol=5e-6, rtol_intrinsics=5e-6)
    order_b, order_t = np.argsort(b.points.ids), np.argsort(t.points.ids)
    assert np.array_equal(b.points.ids[order_b], t.points.ids[order_t])
    assert np.allclose(b.points.xyz[order_b], t.points.xyz[order_t], rtol=5e-6, atol=1e-5)


def test_colmap4_layout_with_rigs_and_frames():
    model = read_model(dataset("dji_m2ea_nadir", "colmap_sparse"))
    assert model.layout == "colmap4"
    assert len(model.images) == 33 and len(model.points) == 10075
    (camera,) = model.cameras.values()
    assert camera.model == "OPENCV" and (camera.width, camera.height) == (640, 512)
    assert mean_reprojection_error(model) == pytest.approx(0.39176, abs=2e-4)


def test_missing_and_empty_folders(tmp_path):
    with pytest.raises(InputError, match="folder not found"):
        read_model(tmp_path / "nope")
    with pytest.raises(InputError, match="not a COLMAP model"):
        read_model(tmp_path)


@pytest.mark.parametrize("which", ["cameras.bin", "images.bin", "points3D.bin"])
def test_truncated_binary_names_the_folder(tmp_path, which):
    copy = tmp_path / "model"
    shutil.copytree(dataset(*CASTLE, "bin"), copy)
    data = (copy / which).read_bytes()
    (copy / which).write_bytes(data[: len(data) // 3])
    with pytest.raises(InputError) as err:
        read_model(copy)
    assert str(copy) in str(err.value) and "corrupt" in str(err.value)


@pytest.mark.parametrize("which", ["images.bin", "points3D.bin"])
def test_garbled_count_in_binary(tmp_path, which):
    copy = tmp_path / "model"
    shutil.copytree(dataset(*CASTLE, "bin"), copy)
    data = bytearray((copy / which).read_bytes())
    data[0:8] = (10**12).to_bytes(8, "little")
    (copy / which).write_bytes(bytes(data))
    with pytest.raises(InputError, match="corrupt"):
        read_model(copy)


def test_truncated_text_model(tmp_path):
    copy = tmp_path / "model"
    shutil.copytree(dataset(*CASTLE, "txt"), copy)
    text = (copy / "points3D.txt").read_text()
    (copy / "points3D.txt").write_text(text[: len(text) // 2])
    with pytest.raises(InputError) as err:
        read_model(copy)
    assert str(copy) in str(err.value)


def test_garbled_text_model(tmp_path):
    copy = tmp_path / "model"
    shutil.copytree(dataset(*CASTLE, "txt"), copy)
    lines = (copy / "cameras.txt").read_text().splitlines()
    lines = [ln if ln.startswith("#") else ln.replace("SIMPLE_RADIAL", "NO_SUCH_MODEL") for ln in lines]
    (copy / "cameras.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as err:
        read_model(copy)
    assert str(copy) in str(err.value)


def test_camera_size_mismatch(tmp_path):
    copy = tmp_path / "model"
    shutil.copytree(dataset(*CASTLE, "txt"), copy)
    text = (copy / "cameras.txt").read_text()
    text = "\n".join(ln if ln.startswith("#") else ln.replace(" 2832 2128 ", " 283 212 ") for ln in text.splitlines())
    (copy / "cameras.txt").write_text(text + "\n")
    with pytest.raises(InputError, match="outside"):
        read_model(copy)


def test_a_model_read_again_is_read_again_only_when_its_files_changed(tmp_path):
    """read_model gives the model it read last while the folder's files are as they were (a bake
    reads its model three times), and reads the files again once one of them is rewritten: the
    pose pycolmap wrote is the pose read, never the one remembered."""
    folder = tmp_path / "odd name (copy)" / "0"
    shutil.copytree(dataset(*CASTLE, "bin"), folder)
    first = read_model(folder)
    assert read_model(folder) is first
    assert read_model(tmp_path / "odd name (copy)" / ".." / "odd name (copy)" / "0") is first  # the same folder
    (folder / "notes.txt").write_text("a file of the user's, not the model's")
    assert read_model(folder) is first  # only the model's own files are compared
    ref = pycolmap.Reconstruction(str(folder))
    iid = sorted(ref.images)[0]
    rng = np.random.default_rng(5)
    image = ref.images[iid]
    moved = pycolmap.Rigid3d(image.cam_from_world().rotation, image.cam_from_world().translation + rng.normal(0, 1, 3))
    ref.frames[image.frame_id].set_cam_from_world(image.camera_id, moved)
    ref.write_binary(str(folder))
    again = read_model(folder)
    assert again is not first
    assert np.allclose(again.images[iid].cam_from_world.translation, moved.translation, atol=1e-12)
    assert not np.allclose(first.images[iid].cam_from_world.translation, moved.translation, atol=1e-3)
    other = read_model(dataset(*CASTLE, "txt"))
    assert other is not again and other.format == "text"
