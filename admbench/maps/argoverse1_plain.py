"""The fast path of the Argoverse 1 vector-map reader: the official layout, with no Python call per
element.

The expat pass of :mod:`admbench.maps.argoverse1_xml` calls back into Python for each of the
~470,000 elements of the two cities' maps (most of the 1.26-1.33 s that loading both cities took
on the 2-core AMD EPYC VM, docs/hdmap.md; the converter's parent loads the maps while it lists
the archives, under the same GIL). The
official files are written one way: ``<node id="…" x="…" y="…" />`` elements, then or between
them ``<way lane_id="…">`` holding ``<tag k="…" v="…" />`` and ``<nd ref="…" />`` children, under
one root element. Here:

* expat checks the document is well-formed, with no handler (no Python call per element);
* the node, tag and nd elements are found by regular expressions in C, each of the three as often
  as its name occurs; the text is cut at ``</way>``, and in each piece only nodes may come before
  ``<way lane_id="…">`` and only tags and refs after it (counts, one loop step per lane, none per
  element): that is where each lane's refs and tags start, and how many nodes precede it;
* every ``<`` must start one of those elements: anything else (another element or
  attribute order, extra attributes, a comment, a CDATA section, an entity or character reference,
  non-self-closing ``node``/``tag``/``nd``, attribute values with tabs or newlines, which expat
  would normalise) makes :func:`plain_columns` answer None.

Under those conditions the expat pass would see exactly these elements, in this order, with these
attribute strings, so the columns are the ones :class:`~admbench.maps.argoverse1_xml._Collector`
collects (tests/test_hdmap.py compares both paths on the real and the synthetic maps). A file the
fast path declines is not an error here: the caller takes the expat pass, which names each defect.
"""

from __future__ import annotations

import re
import xml.parsers.expat
from operator import itemgetter

from admbench.maps.argoverse1_columns import RawColumns

_VALUE = r'"([^"<&\t\n\r]*)"'
_NODE = re.compile(rf"<node id={_VALUE} x={_VALUE} y={_VALUE} ?/>")
_TAG = re.compile(rf"<tag k={_VALUE} v={_VALUE} ?/>")
_ND = re.compile(rf"<nd ref={_VALUE} ?/>")
_ROOT_OPEN = re.compile(r"\s*(?:<\?xml[^<>]*\?>\s*)?<([A-Za-z_][A-Za-z0-9_.-]*)>")
_WAY_OPEN = '<way lane_id="'
_LANE_ID = re.compile(r'([^"<&\t\n\r]*)">')


def _well_formed(data: bytes) -> bool:
    parser = xml.parsers.expat.ParserCreate()
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError:
        return False
    return True


def plain_columns(data: bytes) -> RawColumns | None:
    """The columns of a vector map in the official layout, or None if it is laid out otherwise,
    is not well-formed, or is not UTF-8 (the expat pass then reads it, or names its defect)."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return None
    if "&" in text or "<!" in text or text.count("<?") > (1 if text.lstrip().startswith("<?xml") else 0):
        return None
    head = _ROOT_OPEN.match(text)
    if head is None:
        return None
    close = f"</{head.group(1)}>"
    body_end = text.rfind(close)
    if body_end < 0 or text[body_end + len(close):].strip():
        return None
    if not _well_formed(data):
        return None
    body = text[head.end():body_end]

    nodes = _NODE.findall(body)
    tags = _TAG.findall(body)
    refs = _ND.findall(body)
    if (len(nodes) != body.count("<node ") or len(tags) != body.count("<tag ")
            or len(refs) != body.count("<nd ")):
        return None  # a node, tag or nd element not in the official form

    lane_ids: list[str] = []
    way_nodes_before: list[int] = []
    nd_start = [0]
    tag_start = [0]
    num_nodes = num_tags = num_refs = 0
    *ways, tail = body.split("</way>")
    for piece in ways:  # one step per lane: where each lane's elements start, and the nesting
        before, sep, inside = piece.partition(_WAY_OPEN)
        lane = _LANE_ID.match(inside)
        if lane is None:
            return None
        here = before.count("<node ")
        if before.count("<") != here:
            return None  # something other than nodes between two ways
        num_nodes += here
        lane_tags, lane_refs = inside.count("<tag "), inside.count("<nd ")
        if inside.count("<") != lane_tags + lane_refs:
            return None  # something other than tags and refs inside a way
        num_tags += lane_tags
        num_refs += lane_refs
        lane_ids.append(lane.group(1))
        way_nodes_before.append(num_nodes)
        nd_start.append(num_refs)
        tag_start.append(num_tags)
    if tail.count("<") != tail.count("<node "):
        return None
    first, second, third = itemgetter(0), itemgetter(1), itemgetter(2)
    return RawColumns(node_ids=list(map(first, nodes)), node_xs=list(map(second, nodes)),
                      node_ys=list(map(third, nodes)), lane_ids=lane_ids,
                      way_nodes_before=way_nodes_before, nd_start=nd_start, nd_refs=refs,
                      tag_start=tag_start, tag_keys=list(map(first, tags)), tag_vals=list(map(second, tags)))
