"""Validation of Assembly and Poses documents and of the sequence graph: specific errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cadloc.alignment.errors import (
    BaseMounted,
    CyclicSequence,
    InvalidAssembly,
    InvalidPose,
    NoPathToBase,
    UnknownInstance,
)
from cadloc.alignment.graph import placement_order
from cadloc.alignment.model import Assembly, parse_pose, parse_poses


def doc(sequence, parts=("base", "a", "b", "c"), base="base"):
    return {"name": "t", "parts": {p: f"id-{p}" for p in parts}, "base": base, "sequence": sequence}


def test_order_follows_targets_and_keeps_the_given_order():
    asm = Assembly.from_dict(
        doc([{"part": "b", "onto": ["base", "a"]}, {"part": "a", "onto": "base"}, {"part": "c", "onto": "b"}])
    )
    assert placement_order(asm) == ["base", "a", "b", "c"]
    assert asm.targets("b") == ("base", "a")
    assert np.allclose(asm.gravity, [0, 0, -1])


@pytest.mark.parametrize(
    "sequence, error, words",
    [
        ([{"part": "a", "onto": "x"}], UnknownInstance, "'x'"),
        (
            [{"part": "a", "onto": "b"}, {"part": "b", "onto": "a"}, {"part": "c", "onto": "base"}],
            CyclicSequence,
            "cycle",
        ),
        ([{"part": "a", "onto": "a"}], CyclicSequence, "onto itself"),
        ([{"part": "base", "onto": "a"}], BaseMounted, "base"),
        ([{"part": "a", "onto": "base"}, {"part": "b", "onto": "base"}], NoPathToBase, "'c'"),
        ([{"part": "a", "onto": "base"}, {"part": "a", "onto": "b"}], InvalidAssembly, "twice"),
    ],
)
def test_bad_sequences_are_named(sequence, error, words):
    with pytest.raises(error) as e:
        placement_order(Assembly.from_dict(doc(sequence)))
    assert words in e.value.detail


def test_bad_assembly_documents():
    with pytest.raises(InvalidAssembly, match="no 'sequence'"):
        Assembly.from_dict({"parts": {"a": "x"}, "base": "a"})
    with pytest.raises(UnknownInstance, match="base"):
        Assembly.from_dict(doc([], base="nope"))
    with pytest.raises(InvalidAssembly, match="gravity"):
        Assembly.from_dict({**doc([{"part": "a", "onto": "base"}]), "gravity": [0, 0, 0]})


def test_poses_reject_nan_and_non_unit_quaternions_and_normalise_near_unit_ones():
    with pytest.raises(InvalidPose, match="NaN"):
        parse_pose({"position": [0, math.nan, 0], "orientation": [0, 0, 0, 1]}, "p")
    with pytest.raises(InvalidPose, match="norm 2"):
        parse_pose({"position": [0, 0, 0], "orientation": [0, 0, 0, 2]}, "p")
    with pytest.raises(InvalidPose, match="3 numbers"):
        parse_pose({"position": [0, 0], "orientation": [0, 0, 0, 1]}, "p")
    p = parse_pose({"position": [1, 2, 3], "orientation": [0, 0, 0, 1.0004]}, "p")
    assert np.isclose(np.linalg.norm(p.orientation), 1.0)


def test_poses_documents():
    asm = Assembly.from_dict(
        doc([{"part": "a", "onto": "base"}, {"part": "b", "onto": "a"}, {"part": "c", "onto": "a"}])
    )
    obs = parse_poses(
        {
            "poses": {
                "a": {"position": [0, 0, 0], "orientation": [0, 0, 0, 1]},
                "b": {
                    "pose": {"position": [0, 0, 1], "orientation": [0, 0, 0, 1]},
                    "covariance": np.eye(6).tolist(),
                    "stamp": 3.5,
                },
            }
        },
        asm,
    )
    assert obs["b"].stamp == 3.5 and obs["b"].covariance.shape == (6, 6) and obs["a"].covariance is None
    with pytest.raises(UnknownInstance, match="'zz'"):
        parse_poses({"poses": {"zz": {"position": [0, 0, 0], "orientation": [0, 0, 0, 1]}}}, asm)
    with pytest.raises(InvalidPose, match="positive definite"):
        parse_poses(
            {
                "poses": {
                    "a": {
                        "pose": {"position": [0, 0, 0], "orientation": [0, 0, 0, 1]},
                        "covariance": np.zeros((6, 6)).tolist(),
                    }
                }
            },
            asm,
        )
