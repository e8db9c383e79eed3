"""The memory file's JSON text (:mod:`lic_controller.memory`): its checksum and its text.

The file's ``sha256`` is the SHA-256 of the document's *canonical* JSON (sorted keys, compact,
without ``sha256``): a checksum over the values, so that a file written with another layout
(indented, as older versions wrote it) reads the same. The file itself is the document's
compact JSON in its own key order, ``sha256`` last.

The feedforward's ``N x n`` floats are the whole cost of either text (about 0.5 us a float
for its shortest round-trip repr, 3600 x 3 floats about 6 ms); :func:`document_text` encodes
them once for both.
"""
from __future__ import annotations

import hashlib
import json


def _compact(value, sort_keys: bool = False) -> str:
    """``value`` as compact JSON (no spaces; the C encoder)."""
    return json.dumps(value, sort_keys=sort_keys, separators=(",", ":"))


def _object_text(members) -> str:
    """A JSON object's compact text from ``(key, value's JSON text)`` pairs in their order:
    what ``json.dumps`` writes for a dict of them."""
    return "{" + ",".join(f"{_compact(key)}:{text}" for key, text in members) + "}"


def checksum(body: dict) -> str:
    """SHA-256 (hex) of ``body``'s canonical JSON (sorted keys, compact): the ``sha256`` of a
    document whose other members are ``body``."""
    return hashlib.sha256(_compact(body, sort_keys=True).encode("utf-8")).hexdigest()


def document_text(fields: dict, key: str, values: list) -> str:
    """The compact JSON of ``{**fields, key: values, "sha256": checksum(...)}``, character for
    character what ``json.dumps(..., separators=(",", ":"))`` writes, ``values`` (the large
    member, e.g. the feedforward's nested lists of floats) encoded once for the canonical
    text and the file's text."""
    encoded = _compact(values)
    members = [(k, _compact(v)) for k, v in fields.items()] + [(key, encoded)]
    canonical = sorted([(k, _compact(v, sort_keys=True)) for k, v in fields.items()]
                       + [(key, encoded)])                  # = checksum()'s text
    digest = hashlib.sha256(_object_text(canonical).encode("utf-8")).hexdigest()
    return _object_text(members + [("sha256", _compact(digest))])
