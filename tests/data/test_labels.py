"""Class maps, per-class identities and ignore regions for training."""

from __future__ import annotations

import numpy as np

from stcmot.data import Annotations, Sequence
from stcmot.data.labels import ClassMap, label_sequences


def _seq(name, rows, ignore_rows=()):
    a = np.array(rows, dtype=np.float64).reshape(-1, 10)
    ann = Annotations.from_arrays(
        frame=a[:, 0],
        track_id=a[:, 1],
        boxes=a[:, 2:6],
        score=a[:, 6],
        category=a[:, 7],
        truncation=a[:, 8],
        occlusion=a[:, 9],
    )
    ig = np.array(ignore_rows, dtype=np.float64).reshape(-1, 10)
    ignore = Annotations.from_arrays(
        frame=ig[:, 0], track_id=ig[:, 1], boxes=ig[:, 2:6], category=ig[:, 7]
    )
    return Sequence(name, "visdrone", 3, (100, 80), (), ann, ignore)


def test_class_map_groups_and_untrained():
    cm = ClassMap.from_recipe([1, [4, 5], 9])
    assert cm.lookup(np.array([1, 2, 4, 5, 9, 10, 0])).tolist() == [0, -1, 1, 1, 2, -1, -1]
    assert cm.num_classes == 3


def test_identities_are_contiguous_per_class_across_sequences():
    a = _seq(
        "b_seq",
        [
            [1, 7, 0, 0, 5, 5, 1, 4, 0, 0],
            [2, 7, 1, 0, 5, 5, 1, 4, 0, 0],
            [1, 3, 10, 10, 5, 5, 1, 4, 0, 0],
            [1, 7, 20, 20, 4, 8, 1, 1, 0, 0],  # same raw id, other class: its own numbering
        ],
    )
    b = _seq("a_seq", [[1, 50, 0, 0, 5, 5, 1, 4, 0, 0]])
    labelled, num_ids = label_sequences([a, b], ClassMap.from_recipe([1, 4]))
    assert [ls.sequence.name for ls in labelled] == ["a_seq", "b_seq"]  # sorted by name
    assert num_ids == [1, 3]
    la, lb = labelled
    assert la.identity.tolist() == [0]  # car id 50 in a_seq -> 0
    # b_seq, sorted by (frame, id): (1,3 car) (1,7 car) (1,7 ped) (2,7 car)
    assert lb.cls.tolist() == [1, 1, 0, 1]
    assert lb.identity.tolist() == [1, 2, 0, 2]


def test_untrained_occluded_and_score0_become_ignore():
    s = _seq(
        "s",
        [
            [1, 1, 0, 0, 5, 5, 1, 4, 0, 0],  # trained car
            [1, 2, 10, 0, 5, 5, 1, 2, 0, 0],  # people: not trained -> ignore
            [1, 3, 20, 0, 5, 5, 1, 4, 0, 2],  # heavy occlusion -> ignore
            [1, 4, 30, 0, 5, 5, 0, 4, 0, 0],  # score 0 -> ignore
        ],
        ignore_rows=[[1, 0, 40, 0, 6, 6, 0, 0, 0, 0]],
    )
    (ls,), _ = label_sequences([s], ClassMap.from_recipe([1, 4]), drop_occlusion=2)
    assert ls.objects.track_id.tolist() == [1]
    assert sorted(ls.frame_ignore(1)[:, 0].tolist()) == [10, 20, 30, 40]
    (ls,), _ = label_sequences([s], ClassMap.from_recipe([1, 4], "drop"), drop_occlusion=None)
    assert ls.objects.track_id.tolist() == [1, 3]  # occlusion kept, score-0 ignored
    assert sorted(ls.frame_ignore(1)[:, 0].tolist()) == [30, 40]
    boxes, cls, ids = ls.frame_objects(1)
    assert boxes.tolist() == [[0, 0, 5, 5], [20, 0, 25, 5]]
