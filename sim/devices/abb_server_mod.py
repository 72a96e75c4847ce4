"""open_abb's SERVER.mod message handling, line by line, as pure functions (no socket, no world).

The ABB emulator (`sim.devices.abb_server`) answers what the real controller answers only if
it splits a request as SERVER.mod does, quirks included, so this module transcribes
`PROC ParseMsg` of robotics/open_abb `RAPID/SERVER.mod` (15f4e34fbd5aa7160620a56a132b7259f5e48960)
and the RAPID string built-ins it calls. The rules that follow from it (see
docs/protocols/abb-rapid.md, "How SERVER.mod reads a request"):

- the end is the first '#' (`length := StrMatch(msg,1,"#")`); without one the message is
  corrupt: `nParams := -1`, and `instructionCode` keeps the previous message's code, which
  main then answers "<previous code> 0 ";
- the code is everything before the first space (`StrMatch(msg,ind," ")`), read with
  `StrToVal`; no space at all, or text that is no number: corrupt as above;
- a parameter is the text between two spaces whose second space lies before the '#'
  (`IF newInd > length THEN end := TRUE`): the field just before '#' counts only if a space
  follows it ("7 #", not "7#"); two spaces make an empty field, which counts;
- a field that is no number still counts (`indParam := indParam + 1` whatever
  `StrToVal` returned) and leaves its slot `params{i}` as the last message left it;
- everything after the first '#' is ignored: a second message in the same receive is lost;
- an 11th field writes `params{11}` of `VAR num params{10}`: a RAPID run-time error
  (ERR_OUTOFBND), raised here as `ParamsOverflow`, which SERVER.mod's main ERROR handler
  gets (the emulator models what it does).

Positions are RAPID's: strings are 1-based, `StrMatch` returns `StrLen + 1` when nothing
matches. This module imports nothing of pickfirst.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Sequence

MAX_PARAMS = 10  # VAR num params{10};
RAPID_STRING = 80  # a RAPID string holds at most 80 characters (SocketReceive \Str reads at most that)
NUM_MAX = 3.4028234663852886e38  # RAPID num is a 32-bit float

# StrToVal reads a RAPID num literal: digits, an optional fraction, an optional exponent (abb.py
# sends a sign and leading zeros, "+00500.0", which real controllers read)
_NUM_LITERAL = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")

SERVER_BAD_MSG, SERVER_OK = 0, 1


class ParamsOverflow(Exception):
    """ParseMsg wrote params{11}: a RAPID run-time error (ERR_OUTOFBND) that goes to main's
    ERROR handler. `parsed` is what ParseMsg had stored by then (its writes are not undone)."""

    def __init__(self, parsed: "Parsed") -> None:
        super().__init__(f"ParseMsg: params{{{MAX_PARAMS + 1}}} is outside VAR num params{{{MAX_PARAMS}}}")
        self.parsed = parsed


@dataclass(frozen=True)
class Parsed:
    """ParseMsg's outputs, the globals instructionCode, nParams and params{1..10}."""

    code: float
    n_params: int  # -1: corrupt (no '#', or no readable code)
    params: tuple[float, ...]


# -- the RAPID built-ins ParseMsg and the replies use -----------------------------------------
def str_match(text: str, start: int, pattern: str) -> int:
    """StrMatch(Str, ChPos, Pattern): the 1-based position of the first `pattern` at or after
    `start`, or StrLen(Str) + 1 when there is none."""
    found = text.find(pattern, max(start - 1, 0))
    return len(text) + 1 if found < 0 else found + 1


def str_part(text: str, start: int, length: int) -> str:
    """StrPart(Str, ChPos, Len): `length` characters from the 1-based position `start`."""
    return text[start - 1:start - 1 + length]


def str_to_val(text: str) -> float | None:
    """StrToVal(Str, Val) for a num: the value, or None where RAPID returns FALSE (and leaves
    Val as it was): empty text, anything but a num literal, a value no 32-bit float holds."""
    if not _NUM_LITERAL.fullmatch(text):
        return None
    value = float(text)
    return value if abs(value) <= NUM_MAX else None


def num_to_str(value: float, decimals: int) -> str:
    """NumToStr(Val, Dec): the value rounded to `decimals` decimals, as SERVER.mod's replies
    write every number (NumToStr(instructionCode,0), NumToStr(x,2), NumToStr(q1,3))."""
    if decimals == 0:
        return str(int(math.floor(abs(value) + 0.5)) * (-1 if value < 0 else 1))
    return f"{value:.{decimals}f}"


# -- ParseMsg -------------------------------------------------------------------------------
def parse_msg(msg: str, code: float, params: Sequence[float]) -> Parsed:
    """PROC ParseMsg(string msg) of SERVER.mod, line by line. `code` and `params` are the
    globals instructionCode and params{1..10} as the previous message left them: ParseMsg
    overwrites only what it reads. Raises ParamsOverflow on an 11th field."""
    slots = list(params)
    length = str_match(msg, 1, "#")  # length := StrMatch(msg,1,"#");
    if length > len(msg):  # IF length > StrLen(msg) THEN  !//Corrupt message
        return Parsed(code, -1, tuple(slots))
    ind = 1
    new_ind = str_match(msg, ind, " ") + 1  # newInd := StrMatch(msg,ind," ") + 1;
    value = str_to_val(str_part(msg, ind, new_ind - ind - 1))  # auxOk := StrToVal(subString, instructionCode);
    if value is None:  # IF auxOk = FALSE THEN  !//Impossible to read instruction code
        return Parsed(code, -1, tuple(slots))
    code, ind = value, new_ind
    ind_param = 1
    while True:  # WHILE end = FALSE DO
        new_ind = str_match(msg, ind, " ") + 1
        if new_ind > length:  # IF newInd > length THEN end := TRUE;
            break
        value = str_to_val(str_part(msg, ind, new_ind - ind - 1))
        if ind_param > MAX_PARAMS:  # params{11}: ERR_OUTOFBND
            raise ParamsOverflow(Parsed(code, ind_param - 1, tuple(slots)))
        if value is not None:  # auxOk := StrToVal(subString, params{indParam}); (auxOk unused)
            slots[ind_param - 1] = value
        ind_param += 1  # counted whether or not StrToVal read a number
        ind = new_ind
    return Parsed(code, ind_param - 1, tuple(slots))  # nParams:= indParam - 1;


def compose_reply(code: float, ok: int, add: str) -> str:
    """main's acknowledge string: NumToStr(instructionCode,0) + " " + NumToStr(ok,0) + " " + addString."""
    return f"{num_to_str(code, 0)} {num_to_str(ok, 0)} {add}"
