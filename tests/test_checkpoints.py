"""The checkpoint folder of long runs: an interruption at any moment leaves the last complete checkpoint readable."""

import os
import shutil

import numpy as np
import pytest

from sb3_moorl import checkpoints
from sb3_moorl.checkpoints import read_checkpoint, remove_checkpoints, write_checkpoint


def _save(content: str, interrupt: bool = False):
    def save(path: str) -> None:
        with open(os.path.join(path, "model.zip"), "w") as file:
            file.write(content[: len(content) // 2] if interrupt else content)
        if interrupt:
            raise KeyboardInterrupt  # the machine goes away mid-write

    return save


def _model_file(checkpoint: dict) -> str:
    with open(os.path.join(checkpoint["path"], "model.zip")) as file:
        return file.read()


def test_the_latest_checkpoint_replaces_the_older_ones(tmp_path):
    folder = str(tmp_path)
    assert read_checkpoint(folder) is None
    write_checkpoint(folder, 100, _save("at 100"), {"seed": 0})
    write_checkpoint(folder, 200, _save("at 200"), {"seed": 0})
    checkpoint = read_checkpoint(folder)
    assert checkpoint is not None and checkpoint["num_timesteps"] == 200 and checkpoint["seed"] == 0
    assert _model_file(checkpoint) == "at 200"
    assert sorted(os.listdir(folder)) == ["latest", "step_200"]


@pytest.mark.parametrize("step", [200, 300])
def test_an_interrupted_write_leaves_the_last_complete_checkpoint(tmp_path, step):
    """Also when the interrupted checkpoint has the latest one's step (a resumed run that saves again at once)."""
    folder = str(tmp_path)
    write_checkpoint(folder, 200, _save("complete"), {})
    with pytest.raises(KeyboardInterrupt):
        write_checkpoint(folder, step, _save("the next one", interrupt=True), {})
    checkpoint = read_checkpoint(folder)
    assert checkpoint is not None and checkpoint["num_timesteps"] == 200 and _model_file(checkpoint) == "complete"
    # the next write at that step goes through, over what the interrupted one left
    write_checkpoint(folder, step, _save("written again"), {})
    checkpoint = read_checkpoint(folder)
    assert checkpoint is not None and checkpoint["num_timesteps"] == step and _model_file(checkpoint) == "written again"
    assert len([name for name in os.listdir(folder) if name.startswith("step_")]) == 1


def test_writes_at_one_step_alternate_between_two_folders(tmp_path):
    folder = str(tmp_path)
    names = []
    for content in ("first", "second", "third"):
        names.append(os.path.basename(write_checkpoint(folder, 200, _save(content), {})))
        checkpoint = read_checkpoint(folder)
        assert checkpoint is not None and _model_file(checkpoint) == content
    assert names == ["step_200", "step_200.1", "step_200"]


def test_removing_the_checkpoints_keeps_the_users_files(tmp_path):
    """A `--checkpoint-dir` the user named may hold other files: only the checkpoints go, and the folder if it is empty."""
    folder = tmp_path / "runs"
    write_checkpoint(str(folder), 100, _save("at 100"), {})
    (folder / "notes.txt").write_text("mine")
    (folder / "other_experiment").mkdir()
    remove_checkpoints(str(folder))
    assert sorted(os.listdir(folder)) == ["notes.txt", "other_experiment"]
    os.remove(folder / "notes.txt")
    os.rmdir(folder / "other_experiment")
    write_checkpoint(str(folder), 100, _save("at 100"), {})
    remove_checkpoints(str(folder))
    assert not folder.exists()
    remove_checkpoints(str(folder))  # nothing there: nothing to do


def test_a_state_json_cannot_hold_is_refused_before_anything_is_saved(tmp_path):
    """Not after the whole save() has run, leaving a step folder behind; a numpy step count is a step count."""
    folder = str(tmp_path)
    write_checkpoint(folder, 100, _save("at 100"), {"seed": 0})
    with pytest.raises(TypeError, match=r"Checkpoint state must be JSON-serialisable .*float32"):
        write_checkpoint(folder, 200, _save("at 200"), {"score": np.float32(1.5)})
    assert sorted(os.listdir(folder)) == ["latest", "step_100"]
    write_checkpoint(folder, np.int64(300), _save("at 300"), {"seed": 0})  # type: ignore[arg-type]
    checkpoint = read_checkpoint(folder)
    assert checkpoint is not None and checkpoint["num_timesteps"] == 300 and type(checkpoint["num_timesteps"]) is int


def test_a_latest_that_names_a_removed_checkpoint_says_so(tmp_path):
    folder = str(tmp_path)
    write_checkpoint(folder, 100, _save("at 100"), {"seed": 0})
    shutil.rmtree(os.path.join(folder, "step_100"))
    with pytest.raises(FileNotFoundError, match=r"'latest' names step_100, which has no state\.json .*Put step_100 back"):
        read_checkpoint(folder)


def test_a_checkpoint_replaced_while_it_is_read_gives_the_new_one(tmp_path, monkeypatch):
    """A report reading a running cell: `latest` named step_100, and the run replaced it by step_200 since."""
    folder = str(tmp_path)
    write_checkpoint(folder, 100, _save("at 100"), {"seed": 0})
    write_checkpoint(folder, 200, _save("at 200"), {"seed": 0})  # removes step_100
    stale = iter(["step_100"])  # the reader's first look at `latest`, before the write
    original = checkpoints._latest_name
    monkeypatch.setattr(checkpoints, "_latest_name", lambda folder: next(stale, None) or original(folder))
    checkpoint = read_checkpoint(folder)
    assert checkpoint is not None and checkpoint["num_timesteps"] == 200
