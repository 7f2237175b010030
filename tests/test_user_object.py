"""A user's own object: ``object.json`` beside a mesh, and the object carried through data, weights and trackers."""

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from rgbde.assets import default_object, load_object, write_object_description
from rgbde.assets.object_model import check_recorded_object, mesh_digest
from rgbde.errors import InputError
from rgbde.learn import registry, shards
from rgbde.learn.weights import check_object, training_metadata

EXTENTS = (3.0, 2.0, 1.0)  # file units (say cm): a 3:2:1 box
DIAMETER = 0.15  # metres, the box's space diagonal once scaled


def write_box_mesh(folder, offset=(5.0, -2.0, 1.0)):
    """scripts/textured_box.py's textured box (OBJ + MTL + PNG), off-centre in its file's frame; returns box.obj."""
    import importlib.util

    script = Path(__file__).resolve().parents[1] / "scripts" / "textured_box.py"
    spec = importlib.util.spec_from_file_location("textured_box", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    folder.mkdir(parents=True, exist_ok=True)
    return module.textured_box(folder, offset=offset, cell_px=16).rename(folder / "box.obj")


@pytest.fixture(scope="module")
def box_folder(tmp_path_factory):
    mesh_path = write_box_mesh(tmp_path_factory.mktemp("box"))
    write_object_description(mesh_path, DIAMETER, name="box", source="test", licence="CC0")
    return mesh_path.parent


def test_init_makes_a_centred_metric_object_of_the_given_diameter(box_folder):
    obj = load_object(box_folder)
    assert obj.name == "box" and obj.ref == str(box_folder.resolve())
    assert obj.diameter_m == pytest.approx(DIAMETER, rel=1e-6)
    assert obj.mesh.diameter == pytest.approx(DIAMETER, rel=1e-6)
    v = obj.mesh.vertices.astype(np.float64)
    np.testing.assert_allclose((v.max(axis=0) + v.min(axis=0)) / 2, 0.0, atol=1e-7)
    # The space diagonal of a 3:2:1 box is sqrt(14) units: the extents follow from the diameter alone.
    np.testing.assert_allclose(obj.extents_m, np.array(EXTENTS) * DIAMETER / np.sqrt(14.0), rtol=1e-6)
    assert obj.mesh.texture is not None
    info = json.loads((box_folder / "object.json").read_text())
    assert info["mesh"] == "box.obj" and info["appearance"] == "texture" and info["licence"] == "CC0"
    assert info["mesh_sha256"] == obj.mesh_sha256


def test_one_object_one_identity_whatever_the_ref(box_folder):
    obj = load_object(box_folder)
    assert load_object(box_folder / "object.json") is obj
    assert load_object(str(box_folder)) is obj
    duck = default_object()
    assert load_object("default") is duck and load_object(None) is duck
    assert obj.identity() == {"name": "box", "diameter_m": obj.diameter_m, "mesh_sha256": obj.mesh_sha256}
    assert obj.mesh_sha256 != duck.mesh_sha256
    assert mesh_digest(obj.mesh) == obj.mesh_sha256 and len(obj.mesh_sha256) == 64


def test_init_refuses_what_it_should(tmp_path, box_folder):
    with pytest.raises(InputError, match="exists; pass --force"):
        write_object_description(box_folder / "box.obj", DIAMETER)
    with pytest.raises(InputError, match="mesh file not found"):
        write_object_description(tmp_path / "none.obj", DIAMETER)
    mesh = write_box_mesh(tmp_path / "cm")
    with pytest.raises(InputError, match="not an object's size in metres"):
        write_object_description(mesh, 15.0 * 100)  # centimetres given as metres
    assert not (tmp_path / "cm" / "object.json").exists()
    point = tmp_path / "point" / "point.obj"  # every vertex at one place: nothing to scale
    point.parent.mkdir()
    point.write_text("v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n")
    with pytest.raises(InputError, match="mesh has no extent"):
        write_object_description(point, DIAMETER)
    assert not (tmp_path / "point" / "object.json").exists()


def test_load_names_the_file_and_the_problem(tmp_path):
    with pytest.raises(InputError, match="neither an embedded object"):
        load_object(tmp_path / "nowhere")
    with pytest.raises(InputError, match="has no object.json"):
        load_object(tmp_path)
    mesh = write_box_mesh(tmp_path / "a")
    write_object_description(mesh, DIAMETER)
    info_path = tmp_path / "a" / "object.json"
    good = info_path.read_text()

    info_path.write_text("{not json")
    with pytest.raises(InputError, match=r"object\.json: cannot read"):
        load_object(tmp_path / "a")
    info = json.loads(good)
    del info["scale"]
    info_path.write_text(json.dumps(info))
    with pytest.raises(InputError, match="lacks key 'scale'"):
        load_object(tmp_path / "a")
    info = json.loads(good)
    info["mesh"] = "other.obj"
    info_path.write_text(json.dumps(info))
    with pytest.raises(InputError, match="'other.obj' is not in"):
        load_object(tmp_path / "a")
    # The mesh edited after init (twice as large): its description no longer holds.
    info_path.write_text(good)
    write_box_mesh(tmp_path / "b")
    import trimesh

    big = trimesh.load(tmp_path / "b" / "box.obj", force="mesh", process=False)
    big.apply_scale(2.0)
    big.export(mesh)
    with pytest.raises(InputError, match="changed since the description was written"):
        load_object(tmp_path / "a")


def test_shards_record_their_object_and_refuse_another(tmp_path, box_folder):
    box = load_object(box_folder)
    cfg = registry.data_config("frame", "cpu")
    path, written = shards.write_shard(tmp_path / "box", "frame", cfg, n=2, seed=5, shard=0, num_shards=1,
                                       progress=False, object_ref=str(box_folder))
    assert written
    header, arrays = shards.load_shard(path)
    assert header["object"] == box.identity()
    duck_path, _ = shards.write_shard(tmp_path / "duck", "frame", cfg, n=2, seed=5, shard=0, num_shards=1,
                                      progress=False)
    duck_header, duck_arrays = shards.load_shard(duck_path)
    assert duck_header["object"] == default_object().identity()
    # Same seed, same pose draws, another object: other pixels.
    assert not np.array_equal(np.asarray(arrays["b"]), np.asarray(duck_arrays["b"]))
    # Resuming with the same object keeps the file; another object's data is the user's: refused, not replaced.
    assert not shards.write_shard(tmp_path / "box", "frame", cfg, n=2, seed=5, shard=0, num_shards=1,
                                  progress=False, object_ref=str(box_folder))[1]
    before = path.read_bytes()
    with pytest.raises(InputError, match="holds samples of object 'box'"):
        shards.write_shard(tmp_path / "box", "frame", cfg, n=2, seed=5, shard=0, num_shards=1, progress=False)
    assert path.read_bytes() == before
    assert shards.open_dataset(tmp_path / "box").object == box.identity()
    with pytest.raises(InputError, match="one network is trained for one object"):
        shards.open_datasets([tmp_path / "duck", tmp_path / "box"])
    # Shards written before objects were recorded show the duck.
    assert shards.shard_object({}) == default_object().identity()


def test_a_pickled_sample_maker_rebuilds_its_object(box_folder):
    cfg = registry.data_config("frame", "cpu")
    maker = shards.SampleMaker("frame", cfg, 9, object_ref=str(box_folder))
    first = maker(3)
    clone = pickle.loads(pickle.dumps(maker))  # what a DataLoader worker receives
    assert clone._ctx is None and clone.object_ref == str(box_folder.resolve())
    assert clone.object_identity == load_object(box_folder).identity()
    again = clone(3)
    for key in ("a", "b", "label"):
        np.testing.assert_array_equal(again[key], first[key])


def test_weights_record_the_data_object_and_refuse_another(tmp_path, box_folder):
    from rgbde.learn.train import TrainConfig, train
    from rgbde.learn.weights import read_metadata

    box = load_object(box_folder)
    size = 48
    cfg = registry.data_config("event", "cpu", input_size=size)
    rng = np.random.default_rng(0)
    n = 24
    arrays = {"spikes": rng.normal(0, 2, (n, 9, size, size)).astype(np.float16),
              "label": np.tanh(rng.normal(size=(n, 6))).astype(np.float32)}
    for name, identity in (("box", box.identity()), ("duck", None)):
        header = shards.dataset_header("event", cfg, n=n, seed=0, shard=0, num_shards=1, object_identity=identity)
        header["stats"] = shards._stats(arrays)
        (tmp_path / name).mkdir()
        (tmp_path / name / shards.shard_name("event", 0, 1)).write_bytes(shards.encode_shard(header, arrays))
    tiny = TrainConfig(data_scale="cpu", input_size=size, epochs=2, batch_size=8, lr_step_epochs=1, threads=1,
                       normalisation_samples=8, val_fraction=0.2)
    train("event", tiny, out=tmp_path / "run", data=tmp_path / "box", progress=False, stop_after_epochs=1)
    meta = read_metadata(tmp_path / "run" / "best.safetensors")
    assert {k: meta["object"][k] for k in ("name", "diameter_m", "mesh_sha256")} == box.identity()
    check_object(meta, box, "w")
    with pytest.raises(InputError, match="trained for object 'box'"):
        check_object(meta, default_object(), "w")
    # A run of the box is not continued on the duck's samples (same seeds and sizes otherwise).
    with pytest.raises(InputError, match="trained for object 'box'"):
        train("event", tiny, out=tmp_path / "run", data=tmp_path / "duck", progress=False)
    with pytest.raises(InputError, match="not --object"):
        train("event", tiny, out=tmp_path / "run2", data=tmp_path / "duck", progress=False,
              object_ref=str(box_folder))
    # Weights from before objects had a hash (the first shipped ones) match by name and diameter.
    old = {"object": {"name": "duck", "diameter_m": default_object().diameter_m}}
    check_object(old, default_object(), "w")
    with pytest.raises(InputError, match="not 'box'"):
        check_object(old, box, "w")
    meta_default = training_metadata("event", cfg, registry.make_network("event", size))
    assert meta_default["object"]["mesh_sha256"] == default_object().mesh_sha256


def test_trackers_and_validation_take_the_object_and_refuse_mismatched_weights(box_folder):
    from rgbde.learn.validate import validate
    from rgbde.rig import default_rgb_camera
    from rgbde.track.factory import tracker_factory
    from rgbde.track.predictors import load_frame_predictor

    with pytest.raises(InputError, match="trained for object 'duck'"):
        load_frame_predictor(None, default_rgb_camera(), object_ref=str(box_folder))
    with pytest.raises(InputError, match="trained for object 'duck'"):
        validate("frame", samples=1, seed=0, progress=False, object_ref=str(box_folder))
    with pytest.raises(InputError, match="neither an embedded object"):
        tracker_factory("icp", object_ref="teapot")

    class Seq:
        rgb_camera = default_rgb_camera()

    icp = tracker_factory("icp", object_ref=str(box_folder))(Seq())
    assert icp.fit.diameter_m == pytest.approx(DIAMETER, rel=1e-6)
    predictor = load_frame_predictor(None, default_rgb_camera())
    assert predictor.ctx.object_model is default_object()


def test_recorded_object_check():
    duck = default_object()
    check_recorded_object({}, duck, "seq.h5")  # recordings name no object
    check_recorded_object({"object": "duck"}, duck, "seq.h5")  # simulated before the hash was recorded
    check_recorded_object({"object": "duck", "object_sha256": duck.mesh_sha256}, duck, "seq.h5")
    with pytest.raises(InputError, match="seq.h5: sequence shows object 'box'"):
        check_recorded_object({"object": "box", "object_sha256": "0" * 64}, duck, "seq.h5")


def test_cli_from_mesh_to_a_tracked_sequence(tmp_path, capsys):
    from rgbde.cli.main import main
    from rgbde.io import load_sequence

    mesh = write_box_mesh(tmp_path / "mine")
    assert main(["object", "init", str(mesh), "--diameter", "0.12", "--name", "mine"]) == 0
    assert "use it with --object" in capsys.readouterr().out
    assert main(["object", "show", str(tmp_path / "mine"), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["name"] == "mine" and shown["diameter_m"] == pytest.approx(0.12, rel=1e-6)
    seq_path = tmp_path / "mine.h5"
    assert main(["simulate", "sequence", "--object", str(tmp_path / "mine"), "--seconds", "0.1",
                 "--rgb-scale", "0.25", "--no-progress", "--out", str(seq_path)]) == 0
    with load_sequence(seq_path) as seq:
        assert seq.meta["object"] == "mine"
        assert seq.meta["object_sha256"] == load_object(tmp_path / "mine").mesh_sha256
        assert seq.meta["object_diameter_m"] == pytest.approx(0.12, rel=1e-6)
    capsys.readouterr()
    assert main(["inspect", str(seq_path), "--json"]) == 0
    inspected = json.loads(capsys.readouterr().out)["object"]
    assert inspected["name"] == "mine" and inspected["mesh_sha256"] == load_object(tmp_path / "mine").mesh_sha256
    # Without --object the trackers would follow the duck: refused, naming the sequence.
    assert main(["evaluate", "--data", str(seq_path), "--trackers", "icp", "--fps", "30", "--no-video"]) == 2
    assert f"{seq_path}: sequence shows object 'mine'" in capsys.readouterr().err
    assert main(["evaluate", "--data", str(seq_path), "--trackers", "icp", "--fps", "30", "--no-video", "--json",
                 "--object", str(tmp_path / "mine")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["failures"]["icp"]["30"] == 0


def test_on_the_fly_training_data_shows_the_object(box_folder):
    from rgbde.learn.train import OnTheFlySource

    cfg = registry.data_config("frame", "cpu")
    source = OnTheFlySource("frame", cfg, 4, 3, object_ref=str(box_folder))
    assert source.object == load_object(box_folder).identity()
    clone = pickle.loads(pickle.dumps(source))  # as in a spawned DataLoader worker
    expected = shards.SampleMaker("frame", cfg, 4, object_ref=str(box_folder))(1)
    np.testing.assert_array_equal(clone.get(1)["b"], expected["b"])


def test_event_crop_width_for_larger_objects_goes_from_the_data_into_the_weights(tmp_path, box_folder):
    from rgbde.cli.cmd_dataset import crop_override
    from rgbde.learn.train import TrainConfig, run_data_config, train
    from rgbde.learn.weights import read_metadata
    from rgbde.track.predictors import EventNetPredictor

    assert crop_override("event", None, None) == {}
    assert crop_override("event", "0.3", None) == {"box_width_m": 0.3}
    assert crop_override("event", "object", str(box_folder)) == {"box_width_m": load_object(box_folder).diameter_m}
    for bad in ("30", "wide"):  # centimetres, or not a number
        with pytest.raises(InputError, match="width in metres"):
            crop_override("event", bad, None)
    with pytest.raises(InputError, match="frame samples crop the object's diameter"):
        crop_override("frame", "0.3", None)
    with pytest.raises(InputError, match="the frame net crops"):
        run_data_config("frame", TrainConfig(data_scale="cpu", box_width_m=0.3))

    size, n = 48, 24
    cfg = registry.data_config("event", "cpu", input_size=size, box_width_m=0.3)
    rng = np.random.default_rng(1)
    arrays = {"spikes": rng.normal(0, 2, (n, 9, size, size)).astype(np.float16),
              "label": np.tanh(rng.normal(size=(n, 6))).astype(np.float32)}
    header = shards.dataset_header("event", cfg, n=n, seed=0, shard=0, num_shards=1)
    header["stats"] = shards._stats(arrays)
    (tmp_path / "wide").mkdir()
    (tmp_path / "wide" / shards.shard_name("event", 0, 1)).write_bytes(shards.encode_shard(header, arrays))
    tiny = TrainConfig(data_scale="cpu", input_size=size, epochs=1, batch_size=8, threads=1, normalisation_samples=8,
                       val_fraction=0.2)
    train("event", tiny, out=tmp_path / "run", data=tmp_path / "wide", progress=False)
    meta = read_metadata(tmp_path / "run" / "best.safetensors")
    assert meta["data_config"]["box_width_m"] == 0.3 and meta["object"]["crop_width_m"] == 0.3
    from rgbde.rig import default_event_camera

    assert EventNetPredictor(lambda x: np.zeros(6), meta, default_event_camera()).width_m == 0.3
    # A config that names another crop box than the data's is refused (the samples would not match it).
    with pytest.raises(InputError, match="different data config"):
        train("event", TrainConfig(**{**tiny.__dict__, "box_width_m": 0.207}), out=tmp_path / "run2",
              data=tmp_path / "wide", progress=False)
