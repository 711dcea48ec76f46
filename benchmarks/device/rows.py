"""Reads the JSON rows a benchmark printed (stdin, indented objects among other lines) and prints one line per
row with the named keys: ``python3 rows.py KEY [KEY ...] < output``."""

import json
import sys

text, keys, decoder, at = sys.stdin.read(), sys.argv[1:], json.JSONDecoder(), 0
while (at := text.find("{", at)) >= 0:
    try:
        row, end = decoder.raw_decode(text, at)
    except json.JSONDecodeError:
        at += 1
        continue
    print({k: row.get(k) for k in keys} if keys else row)
    at = end
