"""Methods as records, one merge with a documented precedence, and `--print-config`."""

from helpers import cli_main

from enoto.run.methods import METHODS, Method, build_run_config, explained, resolve


def test_every_method_is_one_record():
    assert all(isinstance(m, Method) and m.name == name for name, m in METHODS.items())


def test_the_layers_stack_preset_method_task_then_set():
    run, sources = resolve(
        "iql",
        "AntMaze_UMaze-v4",
        "d.hdf5",
        preset="cpu",
        offline_steps=700,
        overrides={"online.expectile": "0.8", "eval_episodes": "3"},
    )
    assert (run.offline.hidden_dims, sources["offline.hidden_dims"]) == ((128, 128), "preset cpu")
    assert (run.offline_ratio, sources["offline_ratio"]) == (0.5, "method iql")
    assert (run.offline.expectile, sources["offline.expectile"]) == (0.9, "task antmaze")  # over IQL's 0.7
    assert (run.online.expectile, sources["online.expectile"]) == (0.8, "--set")  # over the task's 0.9
    assert (run.offline_steps, sources["offline_steps"]) == (700, "argument")
    assert (run.offline.actor_lr_decay_steps, sources["offline.actor_lr_decay_steps"]) == (700, "derived")
    assert "offline.tau" not in sources  # the learner's default
    assert resolve("sac", "Hopper-v5", None, preset="smoke")[1]["random_steps"] == "derived"


def test_a_tuple_setting_is_read_from_the_command_line():
    run = build_run_config("cql-sac", "Hopper-v5", "d.hdf5", preset="smoke", overrides={"hidden_dims": "64,64"})
    assert run.offline.hidden_dims == run.online.hidden_dims == (64, 64)


def test_explained_lists_every_field_with_its_source():
    run, sources = resolve("enoto-cql", "Hopper-v5", "d.hdf5", preset="smoke")
    lines = explained(run, sources)
    assert "online.target_rule = 'weighted_min_pair'  # method enoto-cql" in lines
    assert "offline.batch_size = 32  # preset smoke" in lines and "utd_ratio = 1  # default" in lines
    assert len([x for x in lines if x.startswith("online.")]) == 1 + len(run.online.__dataclass_fields__)


def test_print_config_prints_and_runs_nothing(capsys, tmp_path):
    code, out, _ = cli_main(
        capsys,
        "run",
        "--method",
        "iql",
        "--env",
        "Hopper-v5",
        "--dataset",
        "d.hdf5",
        "--out",
        tmp_path / "r",
        "--preset",
        "smoke",
        "--set",
        "eval_episodes=3",
        "--print-config",
    )
    assert code == 0 and "eval_episodes = 3  # --set" in out.splitlines() and not (tmp_path / "r").exists()


def test_finetunes_config_says_which_values_its_checkpoint_gave(capsys, tmp_path, smoke_run):
    code, out, _ = cli_main(
        capsys,
        "finetune",
        "--checkpoint",
        smoke_run / "checkpoints" / "offline_final.ckpt",
        "--out",
        tmp_path / "f",
        "--print-config",
        "--set",
        "online.ucb_lambda=2",
    )
    lines = out.splitlines()
    assert code == 0 and "online.hidden_dims = (32, 32)  # checkpoint" in lines and "method = 'enoto-cql'" in lines
    assert "online.ucb_lambda = 2.0  # --set" in lines and "online.num_critics = 10  # checkpoint" in lines
