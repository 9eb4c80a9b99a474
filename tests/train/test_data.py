"""Training-clip subsets (train/data.clip_subset): the learning curve against the number of clips."""

import numpy as np
import pytest

from mimicam.datasets import windows as W
from mimicam.train.data import clip_subset


def _clips(per_style: int, mixed: int = 0) -> list[W.Episode]:
    eps = []
    for s in range(5):
        for k in range(per_style):
            eps.append(W.Episode(len(eps), f"s{s}_{k}", "train", [], {"style": np.full(8, s)}))
    for k in range(mixed):
        eps.append(W.Episode(len(eps), f"mixed_{k}", "train", [], {"style": np.repeat([0, 3], 4)}))
    return eps


def test_a_subset_keeps_each_styles_share_and_is_the_same_for_a_seed():
    eps = _clips(per_style=6, mixed=2)
    sub = clip_subset(eps, 10, seed=0)
    assert len(sub) == 10 and len({e.clip_id for e in sub}) == 10
    counts = np.bincount([e.single_style if e.single_style is not None else 5 for e in sub], minlength=6)
    assert counts.tolist() == [2, 2, 2, 2, 1, 1]  # round robin over the styles, the mixed clips a sixth group
    assert [e.clip_id for e in clip_subset(eps, 10, seed=0)] == [e.clip_id for e in sub]
    assert [e.clip_id for e in clip_subset(eps, 10, seed=1)] != [e.clip_id for e in sub]
    assert [e.index for e in sub] == sorted(e.index for e in sub)  # dataset order kept
    more = clip_subset(eps, 12, seed=0)
    assert sum(e.single_style is None for e in more) == 2 and len(more) == 12


def test_a_subset_of_none_or_more_than_there_are_is_every_clip_and_below_one_is_refused():
    eps = _clips(per_style=2)
    assert clip_subset(eps, None) == eps and clip_subset(eps, 50) == eps
    with pytest.raises(W.DatasetError, match="max_train_clips"):
        clip_subset(eps, 0)


def test_style_data_trains_on_the_extra_roots_training_clips_and_validates_on_roots(monkeypatch):
    """recipe.data.extra_roots: another rendered world's training clips join the training set (their ids
    kept apart), its validation and test clips do not."""
    from mimicam.models.style_extractor import StyleExtractor
    from mimicam.train import data as D

    def episodes(root, repo_id, keys=None):
        rng = np.random.default_rng(len(str(root)))
        return [W.Episode(i, f"clip_{i:04d}", split, [], {
            "observation.fg": rng.uniform(0.2, 0.8, (20, 6)).astype(np.float32),
            "observation.bg_motion": rng.normal(0, 1, (20, 2, 8, 8)).astype(np.float32),
            "style": np.full(20, i % 5)}) for i, split in enumerate(["train"] * 5 + ["val"] * 2 + ["test"])]

    monkeypatch.setattr(W, "load_episodes", episodes)
    spec = StyleExtractor.window_spec
    one = D.style("/a", "r", spec, crops_per_clip=0)
    two = D.style("/a", "r", spec, crops_per_clip=0, extra_roots=["/world/b"])
    assert one["clips"]["train"] == 5 and two["clips"]["train"] == 10
    assert two["clips"]["val"] == one["clips"]["val"] == 2
    assert len(two["train"]) == 2 * len(one["train"]) and len(two["val"]) == len(one["val"])


def test_style_data_learns_other_roots_as_the_sixth_class(monkeypatch):
    """recipe.data.other_roots: clips of no style (style -1) train and validate as class `other` (id 5);
    a root holding a clip of a style is refused, naming the root and the clip; a five-way extractor
    refuses an `other` sample and trains once it has six classes."""
    import torch

    from mimicam.datasets.geometry import OTHER_ID, STYLE_CLASSES
    from mimicam.models.style_extractor import StyleExtractor
    from mimicam.train import data as D

    def episodes(root, repo_id, keys=None):
        rng = np.random.default_rng(len(str(root)))
        style = (lambda i: -1) if "other" in str(root) else (lambda i: i % 5)
        return [W.Episode(i, f"clip_{i:04d}", split, [], {
            "observation.fg": rng.uniform(0.2, 0.8, (20, 6)).astype(np.float32),
            "observation.bg_motion": rng.normal(0, 1, (20, 2, 8, 8)).astype(np.float32),
            "style": np.full(20, style(i))}) for i, split in enumerate(["train"] * 5 + ["val"] * 2 + ["test"])]

    monkeypatch.setattr(W, "load_episodes", episodes)
    spec = StyleExtractor.window_spec
    one = D.style("/a", "r", spec, crops_per_clip=0, flip=False)
    six = D.style("/a", "r", spec, crops_per_clip=0, flip=False, other_roots=["/other"])
    assert STYLE_CLASSES[OTHER_ID] == "other" and OTHER_ID == 5
    assert six["clips"]["train"] == 10 and six["clips"]["val"] == 4
    labels = six["train"].tensors["style"]
    assert sorted(labels.tolist()) == sorted(one["train"].tensors["style"].tolist() + [OTHER_ID] * 5)
    assert (six["val"].tensors["style"] == OTHER_ID).sum() == 2
    with pytest.raises(W.DatasetError, match=r"/a clip 'clip_0000' .* has style frames"):
        D.style("/a", "r", spec, other_roots=["/a"])
    batch = {k: v[:6] for k, v in six["train"].tensors.items()}
    batch["style"] = labels[-6:]
    with pytest.raises(ValueError, match="n_styles=6"):
        StyleExtractor().compute_loss(batch)
    loss, _ = StyleExtractor(n_styles=6).compute_loss(batch)
    assert torch.isfinite(loss)
    with pytest.raises(ValueError, match="n_styles 7"):
        StyleExtractor(n_styles=7)
