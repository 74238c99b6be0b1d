"""Text values of the files bonemech reads: one parser per kind of value.

Booleans are spelled differently by the files' authors: OpenSim's XML writes ``true`` /
``false`` (and its reader takes ``1`` / ``0`` too); storage headers and external-loads files
from other tools write ``yes`` / ``no``; cost specifications take ``on`` / ``off``. Each
caller passes the spellings its file format accepts (one of the tables below); the parser
strips the text, ignores case, and refuses anything else with an error naming the element and
the accepted spellings.
"""

from __future__ import annotations

from bonemech.errors import BonemechError, DataError

__all__ = ["XML_BOOL", "YES_NO_BOOL", "SWITCH_BOOL", "TRUE_FALSE", "bool_value", "parse_bool"]

#: OpenSim XML properties of type bool (``Property<bool>``: ``true``/``false``, ``1``/``0``)
XML_BOOL = {"true": True, "false": False, "1": True, "0": False}
#: ``XML_BOOL`` and ``yes``/``no`` (storage headers, external loads written by other tools)
YES_NO_BOOL = {**XML_BOOL, "yes": True, "no": False}
#: options of a cost specification: ``true``/``false``, ``yes``/``no``, ``on``/``off``
SWITCH_BOOL = {"true": True, "yes": True, "on": True, "false": False, "no": False, "off": False}
#: the words ``true``/``false`` only
TRUE_FALSE = {"true": True, "false": False}


def bool_value(text: str, spellings: dict[str, bool] = XML_BOOL) -> bool | None:
    """``True``/``False`` for a spelling in ``spellings`` (stripped, any case), else None."""
    return spellings.get(str(text).strip().lower())


def parse_bool(text: str, where: str, spellings: dict[str, bool] = XML_BOOL, *,
               error: type[BonemechError] = DataError) -> bool:
    """The boolean ``text`` spells.

    Parameters
    ----------
    text : str
        The value as written in the file.
    where : str
        The element (file, line, tag), named in the error.
    spellings : dict
        Accepted spellings (lower case) -> value; one of the tables of this module.
    error : BonemechError subclass
        Raised, naming ``where`` and the accepted spellings, when ``text`` is none of them.
    """
    value = bool_value(text, spellings)
    if value is None:
        accepted = ", ".join(spellings)
        raise error(f"{where}: expected true or false ({accepted}), found {text!r}; fix the value")
    return value
