"""Dataset names: each generation preset its own name, no silent overwrite, `data list`'s card,
D4RL's files by name (downloaded from a loopback server in D4RL's path layout), Minari's download."""

import functools
import http.server
import json
import shutil
import threading

import h5py
import pytest
from helpers import cli_main, random_episodes

from enoto import data
from enoto.data import download
from enoto.errors import EnotoError

_main = cli_main


@pytest.fixture
def cache(tmp_path, monkeypatch):
    root = tmp_path / "cache"
    root.mkdir()
    monkeypatch.setenv("ENOTO_DATA_DIR", str(root))
    return root


def test_each_preset_has_its_own_name_and_only_paper_takes_the_bare_one(cache):
    assert data.output_path("hopper-medium-v5", "paper") == cache / "hopper-medium-v5.hdf5"
    for preset in ("smoke", "demo", "cpu"):
        assert data.output_path("hopper-medium-v5", preset) == cache / f"hopper-medium-v5-{preset}.hdf5"
    # the shipped demo file is what `data make … --preset demo` names its file
    assert (data.shipped_dir() / f"{data.preset_name('hopper-medium-v5', 'demo')}.hdf5").exists()


def test_make_and_slice_refuse_an_existing_file_before_any_work(cache, tmp_path, capsys, hopper_file):
    existing = cache / "hopper-medium-v5-smoke.hdf5"
    existing.write_bytes(b"earlier")
    code, _, err = _main(capsys, "data", "make", "hopper-medium-v5", "--preset", "smoke", "--no-progress")
    assert code == 2 and "already exists; give --force" in err and len(err.strip().splitlines()) == 1
    assert existing.read_bytes() == b"earlier" and not (cache / "behaviour").exists()  # nothing trained
    out = tmp_path / "slice.hdf5"
    out.write_bytes(b"earlier")
    code, _, err = _main(capsys, "data", "slice", hopper_file, "--out", out, "--transitions", "100")
    assert code == 2 and "--force" in err and out.read_bytes() == b"earlier"
    code, stdout, _ = _main(capsys, "data", "slice", hopper_file, "--out", out, "--transitions", "100", "--force")
    assert code == 0 and json.loads(stdout)["transitions"] <= 100 and len(data.load(out)) <= 100


def test_a_bare_name_made_at_a_smaller_preset_by_an_earlier_enoto_loads_with_a_note(cache, hopper_file, capsys):
    old = cache / "hopper-medium-v5.hdf5"  # earlier versions named every preset's file alike
    shutil.copy(hopper_file, old)
    with h5py.File(old, "a") as f:
        f["metadata/preset"] = "smoke"
    assert data.resolve("hopper-medium-v5") == old
    err = capsys.readouterr().err
    assert "made with --preset smoke" in err and "hopper-medium-v5-smoke" in err


def test_a_missing_name_points_to_the_preset_files_the_cache_has(cache, hopper_file):
    shutil.copy(hopper_file, cache / "walker2d-medium-v5-cpu.hdf5")
    with pytest.raises(EnotoError, match="the cache holds walker2d-medium-v5-cpu"):
        data.resolve("walker2d-medium-v5")
    with pytest.raises(EnotoError, match=r"enoto data make hopper-expert-v5 --preset smoke"):
        data.resolve("hopper-expert-v5-smoke")


def test_data_list_shows_preset_transitions_episodes_and_score(cache, hopper_file, capsys):
    shutil.copy(hopper_file, cache / "hopper-medium-v5-smoke.hdf5")
    with h5py.File(cache / "hopper-medium-v5-smoke.hdf5", "a") as f:
        f["metadata/preset"] = "smoke"
    code, stdout, _ = _main(capsys, "data", "list", "--json")
    rows = {r["name"]: r for r in map(json.loads, stdout.splitlines())}
    ds = data.load(hopper_file)
    row = rows["hopper-medium-v5-smoke"]
    assert row["where"] == "cached" and row["preset"] == "smoke"
    assert row["transitions"] == len(ds) and row["episodes"] == ds.num_episodes
    expected = data.summary(ds, "Hopper-v5")["normalized_return_mean"]
    assert row["score"] == pytest.approx(expected, abs=0.06)
    assert rows["hopper-medium-v5-demo"]["where"] == "shipped"
    code, table, _ = _main(capsys, "data", "list")
    line = next(x for x in table.splitlines() if "hopper-medium-v5-smoke" in x)
    assert f"{len(ds):,}" in line and " smoke " in line


def test_d4rl_urls_are_d4rls():
    """Spot checks against D4RL's tables (d4rl/infos.py, d4rl/locomotion/__init__.py)."""
    urls = download.d4rl_urls()
    assert urls["hopper-medium-v2"] == "gym_mujoco_v2/hopper_medium-v2.hdf5"
    assert urls["halfcheetah-medium-replay-v1"] == "gym_mujoco_v1/halfcheetah_medium_replay-v1.hdf5"
    assert urls["walker2d-medium-replay-v0"] == "gym_mujoco/walker_mixed.hdf5"
    assert urls["hopper-medium-expert-v0"] == "gym_mujoco/hopper_medium_expert.hdf5"
    assert urls["antmaze-umaze-v0"] == "ant_maze_new/Ant_maze_u-maze_noisy_multistart_False_multigoal_False_sparse.hdf5"
    assert (
        urls["antmaze-medium-play-v1"]
        == "ant_maze_v1/Ant_maze_medium_noisy_multistart_True_multigoal_False_sparse.hdf5"
    )
    assert (
        urls["antmaze-large-diverse-v2"]
        == "ant_maze_v2/Ant_maze_hardest-maze_noisy_multistart_True_multigoal_True_sparse_fixed.hdf5"
    )
    assert (
        "antmaze-umaze-play-v2" not in urls and "antmaze-medium-v2" not in urls and "hopper-full-replay-v0" not in urls
    )
    assert len(urls) == 4 * (5 + 2 * 6) + 3 * 6


def _serve(root):
    """A loopback HTTP server of the folder ``root`` on a free port, in a thread: (the GET paths
    it was asked for, the server)."""
    requests = []

    class Handler(http.server.SimpleHTTPRequestHandler):
        def do_GET(self):
            requests.append(self.path)
            super().do_GET()

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Handler, directory=str(root)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return requests, server


@pytest.fixture
def d4rl_server(tmp_path, hopper_file, monkeypatch):
    """A loopback HTTP server with D4RL's path layout, holding hopper-medium-v2; counts GETs."""
    root = tmp_path / "served"
    (root / "gym_mujoco_v2").mkdir(parents=True)
    shutil.copy(hopper_file, root / "gym_mujoco_v2" / "hopper_medium-v2.hdf5")
    requests, server = _serve(root)
    monkeypatch.setenv("ENOTO_D4RL_URL", f"http://127.0.0.1:{server.server_address[1]}")
    yield requests
    server.shutdown()
    server.server_close()


class _LoopbackStorage:
    """A Minari remote storage that reads a loopback HTTP server (``MINARI_REMOTE=http://HOST:PORT``):
    ``index.json`` lists the datasets and namespaces, every other file sits at its dataset path.
    Minari's own download (which datasets exist, their versions, the namespaces, the copy) runs
    on it unchanged."""

    def __init__(self, name, token=None):
        self.base = f"http://{name}"

    def _get(self, path: str) -> bytes:
        import urllib.request

        with urllib.request.urlopen(f"{self.base}/{path}", timeout=10) as reply:
            return reply.read()

    def _index(self) -> dict:
        return json.loads(self._get("index.json"))

    def list_datasets(self, prefix=None):
        return [d for d in self._index()["datasets"] if prefix is None or d.startswith(prefix)]

    def get_dataset_metadata(self, dataset_id):
        return json.loads(self._get(f"{dataset_id}/data/metadata.json"))

    def download_dataset(self, dataset_id, path):
        for name in ("main_data.hdf5", "metadata.json"):
            target = path / dataset_id / "data" / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(self._get(f"{dataset_id}/data/{name}"))

    def list_namespaces(self):
        return self._index()["namespaces"]

    def download_namespace_metadata(self, namespace, path):
        (path / namespace / "namespace_metadata.json").write_bytes(self._get(f"{namespace}/namespace_metadata.json"))


@pytest.fixture
def minari_server(tmp_path, monkeypatch):
    """A loopback stand-in for Minari's remote holding test/hopper-tiny-v0 (made with Minari's
    DataCollector) and listing test/listed-v0 without its files; the local dataset folder starts
    empty. Yields the GET paths, the server and the served folder."""
    minari = pytest.importorskip("minari", reason="the minari extra is not installed")
    import gymnasium as gym
    from minari.storage import remotes

    served = tmp_path / "served"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(served))
    env = random_episodes(minari.DataCollector(gym.make("Hopper-v5", max_episode_steps=25)), 3)
    env.create_dataset("test/hopper-tiny-v0", eval_env="Hopper-v5", algorithm_name="random", description="tiny")
    (served / "index.json").write_text(
        json.dumps({"datasets": ["test/hopper-tiny-v0", "test/listed-v0"], "namespaces": ["test"]})
    )
    requests, server = _serve(served)
    monkeypatch.setitem(remotes._registry, "http", lambda: _LoopbackStorage)
    monkeypatch.setenv("MINARI_REMOTE", f"http://127.0.0.1:{server.server_address[1]}")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "local"))
    yield requests, server, served
    server.shutdown()
    server.server_close()


def test_minari_downloads_through_its_remote_and_names_an_unknown_id_or_no_network(minari_server):
    requests, server, served = minari_server
    ds = data.load("minari:test/hopper-tiny-v0")  # not on disk: minari downloads it from the stand-in
    assert "/test/hopper-tiny-v0/data/main_data.hdf5" in requests and ds.num_episodes == 3
    with h5py.File(served / "test" / "hopper-tiny-v0" / "data" / "main_data.hdf5") as f:
        assert len(ds) == sum(len(f[f"episode_{k}/rewards"]) for k in range(3))
    asked = len(requests)
    assert len(data.load("minari:test/hopper-tiny-v0")) == len(ds) and len(requests) == asked  # once only
    with pytest.raises(EnotoError, match="could not download it: the server does not give it") as e:
        data.load("minari:test/missing-v0")
    assert "\n" not in str(e.value) and "minari:test/missing-v0" in str(e.value)
    with pytest.raises(EnotoError, match="the server does not give it .*HTTP Error 404"):  # an answer, not no network
        data.load("minari:test/listed-v0")
    server.shutdown()
    server.server_close()
    with pytest.raises(EnotoError, match="could not download it: no network reached the dataset server") as e:
        data.load("minari:test/other-v0")
    assert "\n" not in str(e.value)


def test_d4rl_names_download_once_into_the_cache(cache, d4rl_server, hopper_file, capsys):
    ds = data.load("d4rl:hopper-medium-v2")
    assert len(ds) == len(data.load(hopper_file)) and d4rl_server == ["/gym_mujoco_v2/hopper_medium-v2.hdf5"]
    assert (cache / "d4rl" / "hopper-medium-v2.hdf5").exists()
    assert not list((cache / "d4rl").glob("*.partial"))
    data.load("d4rl:hopper-medium-v2")
    assert len(d4rl_server) == 1  # the second load reads the cache
    assert data.guess_env("d4rl:hopper-medium-v2", ds) == "Hopper-v5"
    code, stdout, _ = _main(capsys, "data", "info", "d4rl:hopper-medium-v2", "--json")
    assert code == 0 and json.loads(stdout)["transitions"] == len(ds)


def test_a_failed_download_leaves_no_file_and_says_so_in_one_line(cache, d4rl_server, capsys):
    code, _, err = _main(capsys, "data", "info", "d4rl:walker2d-medium-v2")  # the server has no such file
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "cannot download" in err and "walker2d_medium-v2.hdf5" in err and "ENOTO_D4RL_URL" in err
    assert not list((cache / "d4rl").glob("*"))


def test_an_unreachable_mirror_and_an_unknown_name_are_one_line(cache, monkeypatch, capsys):
    monkeypatch.setenv("ENOTO_D4RL_URL", "http://127.0.0.1:9/")  # the discard port: connection refused
    code, _, err = _main(capsys, "data", "info", "d4rl:hopper-medium-v2")
    assert code == 2 and "cannot download" in err and len(err.strip().splitlines()) == 1
    code, _, err = _main(capsys, "data", "info", "d4rl:hopper-medium-v9")
    assert code == 2 and "is not a D4RL dataset" in err


def test_a_d4rl_name_without_its_prefix_points_to_it(cache):
    with pytest.raises(EnotoError, match="--dataset d4rl:hopper-medium-v2"):
        data.load("hopper-medium-v2")


def test_minari_downloads_a_dataset_that_is_not_on_disk(tmp_path, monkeypatch):
    minari = pytest.importorskip("minari", reason="the minari extra is not installed")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    asked = []

    def offline(dataset_id, force_download=False):
        asked.append(dataset_id)
        raise ConnectionError("Failed to resolve 'storage.googleapis.com'\nsecond line")

    monkeypatch.setattr(minari, "download_dataset", offline)
    with pytest.raises(EnotoError, match="could not download it: no network .*ConnectionError: Failed to resolve") as e:
        data.load("minari:D4RL/door/human-v2")
    assert asked == ["D4RL/door/human-v2"] and "\n" not in str(e.value)
    (tmp_path / "D4RL" / "door" / "human-v2").mkdir(parents=True)  # on disk: no download asked
    with pytest.raises(EnotoError, match="not found or unreadable"):
        data.load("minari:D4RL/door/human-v2")
    assert asked == ["D4RL/door/human-v2"]


def test_data_make_of_a_d4rl_name_points_to_the_download(cache, capsys):
    code, _, err = _main(capsys, "data", "make", "hopper-medium-v2")
    assert code == 2 and "--dataset d4rl:hopper-medium-v2" in err


def test_the_shipped_demo_file_loads_without_a_note(cache, capsys):
    data.resolve("hopper-medium-v5-demo")  # sliced from the cpu file: its metadata says cpu
    assert capsys.readouterr().err == ""


def test_a_missing_name_gets_advice_that_works(tmp_path, monkeypatch):
    """A makeable name: the `data make` command that writes it; a misspelled one: the closest real
    name, never a `data make` command that data make would refuse."""
    import pytest

    from enoto import data
    from enoto.errors import EnotoError
    from enoto.generation import locomotion as generation

    monkeypatch.setenv("ENOTO_DATA_DIR", str(tmp_path))
    with pytest.raises(EnotoError, match=r"make it with `enoto data make walker2d-medium-v5 --preset cpu`"):
        data.resolve("walker2d-medium-v5-cpu")
    generation.parse_name("walker2d-medium-v5")  # the advised name is one data make takes
    with pytest.raises(EnotoError) as refused:
        data.resolve("walker2d-medum-v5-cpu")
    assert "did you mean 'walker2d-medium-v5-cpu'?" in str(refused.value) and "data make walker2d-medum" not in str(
        refused.value
    )


def test_the_shipped_slice_lists_as_a_slice_of_its_preset():
    from enoto import data

    rows = {r["name"]: r for r in data.listing() if r["where"] == "shipped"}
    assert rows["hopper-medium-v5-demo"]["preset"] == "cpu/slice"  # the first episodes of the cpu file
    assert rows["hopper-medium-replay-v5-demo"]["preset"] == "demo"


def test_minari_ids_and_downloads_fail_in_one_line_that_names_the_cause(monkeypatch, tmp_path):
    """An id without a version is refused before any download; minari's download without
    huggingface_hub names the extra; a connection error says no network reached the server."""
    import types

    import pytest

    from enoto.data import minari_source
    from enoto.errors import EnotoError

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    calls = []
    with pytest.raises(EnotoError, match="not a Minari dataset id"):
        minari_source.download(types.SimpleNamespace(download_dataset=calls.append), "nonsense")
    assert not calls  # refused before minari is asked

    def no_hub(dataset_id):
        raise ModuleNotFoundError("No module named 'huggingface_hub'", name="huggingface_hub")

    with pytest.raises(EnotoError, match=r"without huggingface_hub: pip install 'enoto\[minari\]'"):
        minari_source.download(types.SimpleNamespace(download_dataset=no_hub), "D4RL/door/human-v2")

    def offline(dataset_id):
        raise ConnectionError("Max retries exceeded with url")

    with pytest.raises(EnotoError, match="no network reached the dataset server"):
        minari_source.download(types.SimpleNamespace(download_dataset=offline), "D4RL/door/human-v2")
