#!/usr/bin/env python3
"""Lines of each shipped Rust function and file (test modules left out), longest first.

    tools/fn-lengths.py [--over N] [--files-over M] [PATH...]   (default: src protocol/src)

A function's lines run from its `fn` line to its closing brace; `#[cfg(test)]` items
(test modules) are not counted, in functions or in a file's total. Comments and strings are
skipped when matching braces.
"""
import argparse
import os
import re
import sys

FN = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?(?:const\s+)?(?:async\s+)?(?:unsafe\s+)?(?:extern\s+\"[^\"]*\"\s+)?fn\s+(\w+)")


def code_only(text):
    """The text with comments, strings and chars blanked (newlines kept)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i)); i = j
        elif text.startswith("/*", i):
            j = text.find("*/", i + 2)
            j = n if j < 0 else j + 2
            out.append(re.sub(r"[^\n]", " ", text[i:j])); i = j
        elif c == '"' or (c == "r" and re.match(r'r#*"', text[i:i + 10]) and (i == 0 or not text[i - 1].isalnum())):
            if c == "r":
                m = re.match(r'r(#*)"', text[i:]); end = '"' + m.group(1); j = text.find(end, i + len(m.group(0)))
                j = n if j < 0 else j + len(end)
            else:
                j = i + 1
                while j < n and text[j] != '"':
                    j += 2 if text[j] == "\\" else 1
                j += 1
            out.append(re.sub(r"[^\n]", " ", text[i:j])); i = j
        elif c == "'" and re.match(r"'(\\.|[^\\'])'", text[i:i + 4]) or text.startswith("'\\", i):
            m = re.match(r"'(\\u\{[0-9a-fA-F]+\}|\\.|[^\\'])'", text[i:])
            if m:
                out.append(" " * len(m.group(0))); i += len(m.group(0))
            else:
                out.append(c); i += 1
        else:
            out.append(c); i += 1
    return "".join(out)


def block_end(code, start):
    """Index just past the block whose `{` is the first at or after `start` (or a `;` item)."""
    depth = 0
    for k in range(start, len(code)):
        ch = code[k]
        if ch == ";" and depth == 0:
            return k + 1
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
            if depth == 0:
                return k + 1
    return len(code)


def shipped(code):
    """The code with every `#[cfg(test)]` item blanked."""
    for m in reversed(list(re.finditer(r"#\[cfg\((?:all\()?test\b[^\]]*\]", code))):
        end = block_end(code, m.end())
        code = code[:m.start()] + re.sub(r"[^\n]", " ", code[m.start():end]) + code[end:]
    return code


def measure(path):
    code = shipped(code_only(open(path, encoding="utf-8").read()))
    lines = code.split("\n")
    file_lines = sum(1 for l in lines if l.strip())
    offsets, pos = [], 0
    for l in lines:
        offsets.append(pos); pos += len(l) + 1
    fns = []
    for no, l in enumerate(lines):
        m = FN.match(l)
        if not m:
            continue
        end = block_end(code, offsets[no])
        last = code.count("\n", 0, end)
        if code[end - 1] == ";":
            continue
        fns.append((last - no + 1, m.group(1), no + 1))
    return file_lines, fns


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", default=["src", "protocol/src"])
    ap.add_argument("--over", type=int, default=100, help="list functions longer than this")
    ap.add_argument("--files-over", type=int, default=800, help="list files longer than this")
    a = ap.parse_args()
    files = []
    for p in a.paths:
        for root, _, names in os.walk(p):
            files += [os.path.join(root, n) for n in names if n.endswith(".rs")]
    long_fns, long_files = [], []
    for f in sorted(files):
        total, fns = measure(f)
        if total > a.files_over:
            long_files.append((total, f))
        long_fns += [(n, f, name, line) for n, name, line in fns if n > a.over]
    print(f"functions over {a.over} lines: {len(long_fns)}")
    for n, f, name, line in sorted(long_fns, reverse=True):
        print(f"  {n:5}  {f}:{line}  {name}")
    print(f"files over {a.files_over} lines (shipped, non-blank): {len(long_files)}")
    for n, f in sorted(long_files, reverse=True):
        print(f"  {n:5}  {f}")


if __name__ == "__main__":
    sys.exit(main())
