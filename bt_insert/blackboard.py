"""The blackboard schema: every key of the insertion tree, declared once.

Each key lives under :data:`NAMESPACE`, has a documented type, its writers (the classes
that own it) and a description. Behaviours attach through :func:`attach`, which refuses
keys that are not declared here and writes by anyone but the declared writer. Reading a
declared key that nobody has written yet raises :class:`MissingInputError`, whose message
names the key and its writer; the behaviour base classes turn it into a FAILURE.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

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

    @property
    def written_by(self) -> str:
        """The writers as a phrase, e.g. ``DetectHoles`` or ``Contact or Seat``."""
        return " or ".join(self.writers)


KEYS: dict[str, KeySpec] = {
    spec.name: spec
    for spec in (
        KeySpec("overview", "RGBDFrame", ("DetectHoles",), "Overview capture used for detection"),
        KeySpec(
            "candidates", "list[HoleCandidate]", ("DetectHoles",), "Detected holes, detection order"
        ),
        KeySpec("peg_views", "ViewPair", ("CaptureViews",), "Cross-sectional and angled peg views"),
        KeySpec(
            "in_hand",
            "InHandEstimate | None",
            ("CaptureViews",),
            "Peg offset and yaw in the gripper from the peg views; None without a peg camera",
        ),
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
            ("AttemptLog",),
            "Every insertion attempt in order, the last one current; Approach begins one, "
            "the later steps report into it",
        ),
        KeySpec(
            "plate_heights",
            "dict[int, float]",
            ("TouchPlate", "PlateFromNeighbour"),
            "Per candidate index: the plate height the peg touched beside the hole, or"
            " carried over from a touch beside a nearby one",
        ),
        KeySpec(
            "contact_height_mm",
            "float",
            ("Contact", "Spiral"),
            "Tool height the attempt's depths are measured from: the rim the attempt felt "
            "at the hole, else the plate touched beside it, else where contact was made",
        ),
        KeySpec("inserted", "bool", ("VerifyInserted",), "True once the peg is verified inserted"),
        KeySpec("safety_fault", "str", ("ForceGuard",), "Why the force guard halted motion"),
    )
}


class UndeclaredKeyError(BtInsertError, KeyError):
    """A behaviour asked for a key that is not in :data:`KEYS`, or wrote one it doesn't own."""


class MissingInputError(BtInsertError, KeyError):
    """A declared key was read before any of its writers set it.

    A ``KeyError``, as py_trees' own clients raise for unset keys (``Client.exists``
    relies on that), but printed without the quotes ``KeyError`` adds.

    Args:
        spec: The key.
        detail: What exactly is missing, when the key exists but lacks the needed entry.

    Attributes:
        spec: The key.
    """

    def __init__(self, spec: KeySpec, detail: str = "") -> None:
        what = f": {detail}" if detail else ""
        super().__init__(
            f"missing blackboard input {spec.path}{what} (written by {spec.written_by}: {spec.doc})"
        )
        self.spec = spec

    def __str__(self) -> str:
        return str(self.args[0])


class SchemaClient(py_trees.blackboard.Client):
    """A py_trees client whose reads of unset keys raise :class:`MissingInputError`."""

    def __getattr__(self, name: str) -> Any:
        try:
            return super().__getattr__(name)
        except KeyError:
            spec = KEYS.get(name)
            if spec is None:
                raise
            raise MissingInputError(spec) from None


def client(
    owner: str,
    name: str,
    read: Iterable[str] = (),
    write: Iterable[str] = (),
    lineage: Iterable[str] = (),
) -> SchemaClient:
    """A blackboard client for ``owner`` with declared keys only.

    Args:
        owner: Class name of the user, checked against each written key's writers.
        name: Client name shown in blackboard introspection.
        read: Key names it reads.
        write: Key names it writes.
        lineage: The owner's base classes: a subclass of a writer writes as it does.

    Returns:
        A client whose attributes are the key names (``client.candidates``).

    Raises:
        UndeclaredKeyError: If a key is not declared or ``owner`` is not its writer.
    """
    board = SchemaClient(name=name, namespace=NAMESPACE)
    for key in read:
        if key not in KEYS:
            raise UndeclaredKeyError(f"{owner} reads undeclared blackboard key {key!r}")
        board.register_key(key=key, access=py_trees.common.Access.READ)
    for key in write:
        spec = KEYS.get(key)
        if spec is None:
            raise UndeclaredKeyError(f"{owner} writes undeclared blackboard key {key!r}")
        if not any(o in spec.writers for o in (owner, *lineage)):
            raise UndeclaredKeyError(f"{owner} may not write {spec.path}; writers: {spec.writers}")
        board.register_key(key=key, access=py_trees.common.Access.WRITE)
    return board


def attach(
    behaviour: py_trees.behaviour.Behaviour,
    read: Iterable[str] = (),
    write: Iterable[str] = (),
) -> SchemaClient:
    """Attaches a blackboard client for ``behaviour`` with declared keys only.

    Args:
        behaviour: The behaviour that will use the client.
        read: Key names it reads.
        write: Key names it writes.

    Returns:
        A client whose attributes are the key names (``client.candidates``).

    Raises:
        UndeclaredKeyError: If a key is not declared or the behaviour (or a class it
            derives from) is not its writer.
    """
    bases = [cls.__name__ for cls in type(behaviour).__mro__[1:]]
    board = client(type(behaviour).__name__, behaviour.name, read, write, bases)
    # What attach_blackboard_client does, so introspection sees the client.
    behaviour.blackboards.append(board)
    return board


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
