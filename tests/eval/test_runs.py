import pytest

from mimicam.eval.runs import eval_episodes

KEYS = ["action.camera_motion", "style"]


def test_eval_episodes_split_and_all(eval_datasets):
    root, repo = eval_datasets["main"], eval_datasets["repo_id"]
    test, used = eval_episodes(root, repo, KEYS, "test")
    every, used_all = eval_episodes(root, repo, KEYS, "all")
    assert used == "test" and {e.split for e in test} == {"test"}
    assert used_all == "all" and len(every) > len(test) and {e.split for e in every} >= {"train", "val", "test"}


def test_eval_episodes_falls_back_when_the_split_is_empty(eval_datasets):
    eps, used = eval_episodes(eval_datasets["maps"], eval_datasets["repo_id"], KEYS, "val")
    assert used == "train" and eps and all(e.split == "train" for e in eps)
    with pytest.raises(Exception):
        eval_episodes(str(eval_datasets["maps"]) + "_missing", eval_datasets["repo_id"], KEYS, "all")
