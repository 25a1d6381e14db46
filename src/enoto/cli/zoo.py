"""``enoto zoo {list,add}``: the pre-trainings kept for fine-tuning (:mod:`enoto.zoo`; the
``enoto`` entry point in :mod:`enoto.cli` dispatches here)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import tyro


def zoo_list(json_output: Annotated[bool, tyro.conf.arg(name="json")] = False) -> None:
    """List the zoo's pre-trainings ($ENOTO_ZOO, else the checkout's zoo/) and the agents shipped with
    enoto: name, method, dataset, seed, the step reached of those planned, the last offline score;
    `zoo:NAME` fine-tunes one.

    Args:
        json_output: One JSON object per line instead of a table.
    """
    from enoto import zoo

    found = zoo.entries()
    if json_output:
        for e in found:
            print(json.dumps(e.row()))
        return
    if not found:
        print(f"no pre-trainings in {zoo.root()} (`enoto zoo add RUN --name NAME` adds one)")
        return
    print(f"{'where':8} {'name':34} {'method':10} {'dataset':28} {'seed':>4} {'step':>15} {'score':>6}")
    for e in found:
        step = f"{e.step:,}" if e.finished else f"{e.step:,}/{e.offline_steps:,}"
        score = "-" if e.score is None else f"{e.score:.1f}"
        print(f"{e.where:8} {e.name:34} {e.method:10} {e.dataset:28} {e.seed:>4} {step:>15} {score:>6}")


def zoo_add(
    run: tyro.conf.Positional[Path],
    name: str,
    dataset_name: str | None = None,
    make_command: str | None = None,
    force: bool = False,
) -> None:
    """Copy a pre-training's run folder into the zoo: its config, records and offline checkpoint
    (the final one, else the latest: an unfinished pre-training that goes on later), never its
    online files or replay, and a CARD.md saying how it was made.

    Args:
        run: The run folder (`enoto pretrain --out`, or one seed's folder of `--seeds`).
        name: The entry's name (fine-tuned as zoo:NAME).
        dataset_name: The name its dataset resolves by once made (default: the file's stem).
        make_command: The command that makes that dataset, for the card.
        force: Replace an entry of that name.
    """
    from enoto import zoo
    from enoto.errors import EnotoError

    if not (run / "config.json").exists():
        raise EnotoError(f"'{run}' is not a run folder (no config.json)")
    made = zoo.add(run, name, dataset_name=dataset_name, make_command=make_command, force=force)
    print(json.dumps(made.row()))


ZOO_COMMANDS = {"list": zoo_list, "add": zoo_add}
