"""The raw columns of an Argoverse 1 vector map: what both of its readers produce and one assembly
checks.

The expat pass (:class:`~admbench.maps.argoverse1_xml._Collector`) and the fast path for the
official layout (:func:`~admbench.maps.argoverse1_plain.plain_columns`) each hand a
:class:`RawColumns` to :func:`~admbench.maps.argoverse1_xml._assemble`; both import it from here,
so neither reader depends on the other's module for the type they share.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class RawColumns:
    """A vector map's attribute strings, in file order, before any conversion or check.
    ``*_problem`` is the first layout defect the expat pass saw in that kind of element (None:
    none), raised by the assembly at the point where it checks that kind, so both readers report
    the same first error."""

    node_ids: list[str]
    node_xs: list[str]
    node_ys: list[str]
    lane_ids: list[str]
    way_nodes_before: list[int]  # nodes defined before each way
    nd_start: list[int]  # [W+1] offsets into nd_refs
    nd_refs: list[str]
    tag_start: list[int]  # [W+1] offsets into tag_keys / tag_vals
    tag_keys: list[str]
    tag_vals: list[str]
    node_problem: str | None = None
    lane_problem: str | None = None
    nd_problem: int | None = None  # index of the first <nd> whose first attribute is not ref
    tag_problem: int | None = None  # index of the first <tag> without k then v
