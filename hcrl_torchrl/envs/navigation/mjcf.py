"""A few helpers to write MJCF (MuJoCo's XML) from Python structures."""

from __future__ import annotations

import xml.etree.ElementTree as ET

__all__ = ["element", "to_xml"]


def _format(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return " ".join(_format(v) for v in value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def element(tag: str, *children: ET.Element, **attributes) -> ET.Element:
    """``element("geom", type="sphere", size=(0.1,))`` -> ``<geom type="sphere" size="0.1"/>``.

    ``None`` attributes are left out; a trailing underscore is stripped (``class_`` -> ``class``).
    """
    node = ET.Element(tag, {k.rstrip("_"): _format(v) for k, v in attributes.items() if v is not None})
    node.extend(children)
    return node


def to_xml(root: ET.Element) -> str:
    return ET.tostring(root, encoding="unicode")
