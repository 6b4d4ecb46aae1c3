"""The semantic graph of a TOG dataset: tasks, object classes and what relates them, as data.

GCNGrasp (Murali et al., 2020) scores a grasp for a task through a graph convolution over a
knowledge graph of tasks, object classes and the concepts linking them, and that graph is what
lets it generalise to tasks and classes never seen with grasp labels: a held-out task keeps its
edges while its labels are withheld. :class:`SemanticGraph` is that graph as plain values:

- ``nodes``: node names; ``kinds``: one kind per node (``task``, ``class``, ``part``,
  ``superclass``, ``concept``, ...). A node is the pair ``(kind, name)``: the synthetic task
  ``brush`` and the class ``brush`` are two nodes.
- ``edges``: int64 ``(E, 2)`` node indices (undirected: the model's graph convolution
  symmetrises them); ``edge_types``: one relation name per edge (``needs``, ``has_part``,
  ``is_a``, ...).

Sources: :func:`datamodules.tog.synthetic.synthetic_graph` (from the generator's own structure)
and :func:`read_edge_list` (TaskGrasp's ``knowledge_graph`` folder, plain text only; nothing is
unpickled). :meth:`SemanticGraph.shuffled` is the control with the same nodes and number of
edges, the edges redrawn at random (same relation types, each edge between the same two node
kinds). ``as_dict`` / ``from_dict`` give the plain values a checkpoint stores.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

from zoo.errors import DataError

__all__ = ["SemanticGraph", "read_edge_list", "EDGE_LIST_SUFFIXES"]

#: files of a ``knowledge_graph`` folder read as edge lists; anything else there is left unread
EDGE_LIST_SUFFIXES = (".tsv", ".txt")


@dataclass
class SemanticGraph:
    """Nodes ``(kind, name)``, undirected typed edges ``(E, 2)`` between them (see the module)."""

    nodes: list[str]
    kinds: list[str]
    edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    edge_types: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.nodes = [str(n) for n in self.nodes]
        self.kinds = [str(k) for k in self.kinds]
        self.edges = np.asarray(self.edges, np.int64).reshape(-1, 2)
        self.edge_types = [str(t) for t in self.edge_types]
        if len(self.kinds) != len(self.nodes):
            raise ValueError(f"SemanticGraph: {len(self.nodes)} nodes but {len(self.kinds)} kinds")
        if len(self.edge_types) != len(self.edges):
            raise ValueError(f"SemanticGraph: {len(self.edges)} edges but {len(self.edge_types)} edge types")
        if len(self.edges) and (self.edges.min() < 0 or self.edges.max() >= len(self.nodes)):
            raise ValueError(f"SemanticGraph: edge node index out of range [0, {len(self.nodes)})")
        keys = list(zip(self.kinds, self.nodes))
        if len(set(keys)) != len(keys):
            dup = next(k for k in keys if keys.count(k) > 1)
            raise ValueError(f"SemanticGraph: node {dup[0]}:{dup[1]} given twice")
        self._index = {k: i for i, k in enumerate(keys)}

    def __len__(self) -> int:
        return len(self.nodes)

    def index(self, kind: str, name: str) -> int:
        """The node index of ``(kind, name)``, −1 when the graph has no such node."""
        return self._index.get((str(kind), str(name)), -1)

    def neighbours(self, kind: str, name: str) -> set[tuple[str, str]]:
        """``(kind, name)`` of the nodes joined to ``(kind, name)`` by an edge."""
        i = self.index(kind, name)
        out = set()
        for a, b in self.edges:
            if a == i or b == i:
                j = b if a == i else a
                out.add((self.kinds[j], self.nodes[j]))
        return out

    def shuffled(self, seed: int = 0) -> "SemanticGraph":
        """The control: the same nodes and the same number of edges of each relation type, each edge
        redrawn between random nodes of the same two kinds (seeded; no self-loop, no edge twice).

        Degrees are not kept; what a node is joined to is random, so any figure the graph gives that
        the shuffled graph also gives comes from the graph's size, not from its content."""
        rng = np.random.default_rng(int(seed))
        by_kind: dict[str, np.ndarray] = {k: np.flatnonzero(np.asarray(self.kinds) == k) for k in set(self.kinds)}
        seen: set[tuple[int, int]] = set()
        out = np.zeros_like(self.edges)
        for e, (a, b) in enumerate(self.edges):
            ka, kb = self.kinds[a], self.kinds[b]
            for _ in range(100):
                i, j = int(rng.choice(by_kind[ka])), int(rng.choice(by_kind[kb]))
                key = (min(i, j), max(i, j))
                if i != j and key not in seen:
                    break
            seen.add(key)
            out[e] = (i, j)
        return SemanticGraph(list(self.nodes), list(self.kinds), out, list(self.edge_types))

    def as_dict(self) -> dict:
        """Plain values (lists of str and int): what a checkpoint stores."""
        return {"nodes": list(self.nodes), "kinds": list(self.kinds), "edges": self.edges.tolist(),
                "edge_types": list(self.edge_types)}

    @classmethod
    def from_dict(cls, d: dict) -> "SemanticGraph":
        return cls(list(d["nodes"]), list(d["kinds"]), np.asarray(d.get("edges") or np.zeros((0, 2)), np.int64),
                   list(d.get("edge_types") or []))

    @classmethod
    def from_triples(cls, triples: Iterable[tuple[str, str, str, str, str]]) -> "SemanticGraph":
        """From ``(head kind, head name, relation, tail kind, tail name)`` rows; nodes in order of first use,
        repeated triples kept once."""
        nodes, kinds, index = [], [], {}
        edges, types, seen = [], [], set()

        def node(kind: str, name: str) -> int:
            if (kind, name) not in index:
                index[(kind, name)] = len(nodes)
                nodes.append(name)
                kinds.append(kind)
            return index[(kind, name)]

        for hk, hn, rel, tk, tn in triples:
            a, b = node(hk, hn), node(tk, tn)
            if (a, rel, b) in seen:
                continue
            seen.add((a, rel, b))
            edges.append((a, b))
            types.append(rel)
        return cls(nodes, kinds, np.asarray(edges, np.int64).reshape(-1, 2), types)


def _node(token: str, tasks: set[str], classes: set[str], where: str) -> tuple[str, str]:
    kind, sep, name = token.partition(":")
    if sep:
        if not kind or not name:
            raise DataError(f"{where}: node {token!r} must be '<kind>:<name>' or '<name>'")
        return kind, name
    if token in tasks and token in classes:
        raise DataError(f"{where}: node {token!r} is both a task and an object class; write task:{token} or class:{token}")
    return ("task" if token in tasks else "class" if token in classes else "concept"), token


def read_edge_list(paths: Iterable, tasks: Iterable[str] = (), classes: Iterable[str] = ()) -> SemanticGraph:
    """A graph from plain-text edge lists: one edge a line, ``<head>\\t<relation>\\t<tail>``.

    A node is ``<kind>:<name>`` (``task:pour``, ``class:mug``, ``part:handle``) or a bare
    ``<name>``: a task when ``tasks`` names it, else a class when ``classes`` does, else kind
    ``concept`` (a name that is both a task and a class must carry its kind). Blank lines and ``#``
    comments are skipped. A file that is not UTF-8 text or a line that is not three tab-separated
    fields is a one-line :class:`~zoo.errors.DataError` naming ``file:line``.
    """
    tasks, classes = set(map(str, tasks)), set(map(str, classes))
    triples = []
    for path in paths:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise DataError(f"{path}: not a UTF-8 text edge list (a knowledge-graph file is read as plain "
                            "'<head>\\t<relation>\\t<tail>' lines; binary files such as pickles are not read)") from None
        except OSError as exc:
            raise DataError(f"{path}: unreadable edge list ({exc.strerror or exc})") from None
        for n, line in enumerate(text.splitlines(), 1):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            fields = [f.strip() for f in line.split("\t")]
            if len(fields) != 3 or not all(fields):
                raise DataError(f"{path}:{n}: expected '<head>\\t<relation>\\t<tail>' (three tab-separated fields), "
                                f"got {line.strip()[:80]!r}")
            where = f"{path}:{n}"
            hk, hn = _node(fields[0], tasks, classes, where)
            tk, tn = _node(fields[2], tasks, classes, where)
            triples.append((hk, hn, fields[1], tk, tn))
    return SemanticGraph.from_triples(triples)
