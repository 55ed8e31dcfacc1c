"""The blackboard schema: every key of the insertion tree, declared once.

Each key lives under :data:`NAMESPACE`, has a documented type, its writers (the behaviour
classes that own it) and a description. Behaviours
attach through :func:`attach`, which refuses keys that are not declared here and writes
by anyone but the declared writer.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import py_trees

from bt_insert.errors import BtInsertError

NAMESPACE = "/insert"


@dataclass(frozen=True)
class KeySpec:
    """Declaration of one blackboard key.

    Attributes:
        name: Key name inside the namespace.
        type_name: Python type of the value, as documentation.
        writers: Behaviour class names allowed to write it.
        doc: What the value means.
    """

    name: str
    type_name: str
    writers: tuple[str, ...]
    doc: str

    @property
    def path(self) -> str:
        """Absolute key, e.g. ``/insert/candidates``."""
        return f"{NAMESPACE}/{self.name}"


KEYS: dict[str, KeySpec] = {
    spec.name: spec
    for spec in (
        KeySpec("overview", "RGBDFrame", ("DetectHoles",), "Overview capture used for detection"),
        KeySpec(
            "candidates", "list[HoleCandidate]", ("DetectHoles",), "Detected holes, detection order"
        ),
        KeySpec("peg_views", "ViewPair", ("CaptureViews",), "Cross-sectional and angled peg views"),
        KeySpec(
            "hole_views",
            "list[ViewPair]",
            ("CaptureViews",),
            "Per candidate: cross and angled views",
        ),
        KeySpec("hole_answers", "list[Answer]", ("RankHoles",), "Scorer answer per candidate"),
        KeySpec("hole_ranking", "list[int]", ("RankHoles",), "Candidate indices, best first"),
        KeySpec(
            "yaw_hypotheses",
            "dict[int, list[YawHypothesis]]",
            ("EstimateYaw",),
            "Per hole rank: yaw hypotheses, best first",
        ),
        KeySpec(
            "attempts",
            "list[AttemptRecord]",
            ("Approach", "Contact", "Spiral", "VerifyInserted", "ForceGuard"),
            "Every insertion attempt, in order; the last one is the current one",
        ),
        KeySpec("contact_height_mm", "float", ("Contact",), "Tool height where contact was made"),
        KeySpec("inserted", "bool", ("VerifyInserted",), "True once the peg is verified inserted"),
        KeySpec("safety_fault", "str", ("ForceGuard",), "Why the force guard halted motion"),
    )
}


class UndeclaredKeyError(BtInsertError, KeyError):
    """A behaviour asked for a key that is not in :data:`KEYS`, or wrote one it doesn't own."""


def attach(
    behaviour: py_trees.behaviour.Behaviour,
    read: Iterable[str] = (),
    write: Iterable[str] = (),
) -> py_trees.blackboard.Client:
    """Attaches a blackboard client for ``behaviour`` with declared keys only.

    Args:
        behaviour: The behaviour that will use the client.
        read: Key names it reads.
        write: Key names it writes.

    Returns:
        A client whose attributes are the key names (``client.candidates``).

    Raises:
        UndeclaredKeyError: If a key is not declared or the behaviour is not its writer.
    """
    owner = type(behaviour).__name__
    client = behaviour.attach_blackboard_client(name=behaviour.name, namespace=NAMESPACE)
    for name in read:
        if name not in KEYS:
            raise UndeclaredKeyError(f"{owner} reads undeclared blackboard key {name!r}")
        client.register_key(key=name, access=py_trees.common.Access.READ)
    for name in write:
        spec = KEYS.get(name)
        if spec is None:
            raise UndeclaredKeyError(f"{owner} writes undeclared blackboard key {name!r}")
        if owner not in spec.writers:
            raise UndeclaredKeyError(f"{owner} may not write {spec.path}; writers: {spec.writers}")
        client.register_key(key=name, access=py_trees.common.Access.WRITE)
    return client


def read_value(name: str, default: object = None) -> object:
    """Reads a declared key from outside the tree (runner, reports, tests).

    Args:
        name: Key name inside the namespace.
        default: Returned when the key is unset.

    Returns:
        The stored value or ``default``.

    Raises:
        UndeclaredKeyError: If the key is not declared.
    """
    if name not in KEYS:
        raise UndeclaredKeyError(f"undeclared blackboard key {name!r}")
    storage = py_trees.blackboard.Blackboard.storage
    return storage.get(KEYS[name].path, default)
