"""What a step costs, counted from the generated code: the operators in the source of the step
function, each helper's counted once per call, every branch counted (an upper bound of one
step's work), and the bytes of the state and of the constants."""

from __future__ import annotations

import re

from .design import ExportDesign

#: The sizes of the C types the exports use [bytes].
SIZES = {"uint16_t": 2, "uint32_t": 4, "int32_t": 4, "float": 4, "unsigned": 4}
#: Operator kinds, by the patterns that find them in code written with spaces around every
#: binary operator (a unary minus is written against its operand).
_KINDS = {
    "multiplies": r" \* ",
    "divides": r" / ",
    "adds": r" [+-] |(?<=[ (?:])-(?=[A-Za-z(])",
    "compares": r" (?:[<>]=?|[=!]=) ",
    "bitwise": r" [&|^] ",
    "conversions": r"\((?:float|u?int(?:16|32|64)_t)\)",
    "table_reads": r"\w\[",
}


def _strip_comments(code: str) -> str:
    return re.sub(r"/\*.*?\*/", " ", code, flags=re.S)


def function_body(code: str, name: str) -> str:
    """The body of the C function ``name`` (between its outermost braces)."""
    match = re.search(rf"\b{name}\([^;{{]*\)\s*\{{", code)
    if match is None:
        raise ValueError(f"no function {name} in the code")
    depth, start = 1, match.end()
    for index in range(start, len(code)):
        depth += {"{": 1, "}": -1}.get(code[index], 0)
        if depth == 0:
            return code[start:index]
    raise ValueError(f"function {name} is not closed")


def _count(body: str) -> dict[str, int]:
    return {kind: len(re.findall(pattern, body)) for kind, pattern in _KINDS.items()}


#: The sources' static helpers, counted per call.
HELPERS = ("counts_between", "clamp_volts", "sat32", "mul_q", "mul_wide")


def operations(code: str, prefix: str, helpers: tuple[str, ...] = HELPERS) -> dict[str, int]:
    """Operators of ``<prefix>_step`` by kind, with those of each helper it calls (and those
    the helper calls), per call."""
    code = _strip_comments(code)
    present = [h for h in helpers if re.search(rf"\b{h}\([^;{{]*\)\s*\{{", code)]

    def cost(body: str) -> dict[str, int]:
        total = _count(body)
        for helper in present:
            calls = len(re.findall(rf"\b{helper}\(", body))
            if calls:
                for kind, n in cost(function_body(code, helper)).items():
                    total[kind] += calls * n
        return total

    return cost(function_body(code, f"{prefix}_step"))


def memory(code: str, design: ExportDesign) -> dict[str, int]:
    """Bytes of the state struct and of the constants the source declares (a table's
    entries each)."""
    constants = re.findall(r"^static const (\w+) \w+(?:\[(\d+)\])?", _strip_comments(code),
                           flags=re.M)
    return {"state_bytes": sum(SIZES[ctype] for ctype, _, _ in design.state_fields()),
            "constant_bytes": sum(SIZES[ctype] * int(entries or 1)
                                  for ctype, entries in constants)}


__all__ = ["HELPERS", "SIZES", "function_body", "memory", "operations"]
