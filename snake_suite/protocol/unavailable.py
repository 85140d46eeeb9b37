"""One place where a figure that cannot be computed becomes 'n/a', with why.

A NaN in a written table says nothing: a reader cannot tell a diverged
episode from a velocity outside the baselines' range, or from a bug. A
command that writes a table calls `mark` first: each NaN cell of the
columns it names is written as `NOT_AVAILABLE` ('n/a'), the row's `notes`
column says why, and `mark` returns one line per column for the command
to print, so nothing goes unsaid.

'n/a' is one of pandas' default missing-value strings, so `pd.read_csv`
(and `tables.read_table`) reads the cell back as NaN: every reader sees
the same numbers as before. A table without NaN in those columns is
returned unchanged (no `notes` column), so such files keep their bytes.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import pandas as pd

__all__ = ['NOT_AVAILABLE', 'NOTES', 'mark']

NOT_AVAILABLE = 'n/a'
NOTES = 'notes'

Reason = str | pd.Series  # one reason for every row, or one per row.


def mark(table: pd.DataFrame, reasons: Mapping[str, Reason]
         ) -> tuple[pd.DataFrame, list[str]]:
  """`table` for writing, with its uncomputable figures made explicit.

  Args:
    table: A table about to be written (not changed).
    reasons: Column -> why its NaN cells could not be computed: a string,
      or a Series of strings aligned with `table`'s index (per row).

  Returns:
    (the table to write, one summary line per column that had NaN cells:
    'COLUMN is n/a in K of N rows: REASON').
  """
  table = table.copy()
  notes = pd.Series([''] * len(table), index=table.index, dtype=object)
  if NOTES in table.columns:
    notes = table[NOTES].fillna('').astype(str)
  lines = []
  for column, reason in reasons.items():
    if column not in table.columns:
      continue
    missing = table[column].isna()
    if not missing.any():
      continue
    why = (reason if isinstance(reason, pd.Series)
           else pd.Series(reason, index=table.index)).astype(str)
    values = table[column].astype(object)
    values[missing] = NOT_AVAILABLE
    table[column] = values
    for i in np.flatnonzero(missing.to_numpy()):
      label = table.index[i]
      text = f'{column}: {why[label]}'
      notes[label] = f'{notes[label]}; {text}' if notes[label] else text
    distinct = list(dict.fromkeys(why[missing]))
    shown = distinct[0] + (f' (and {len(distinct) - 1} other reasons, see '
                           f'the {NOTES} column)' if len(distinct) > 1 else '')
    lines.append(f'{column} is {NOT_AVAILABLE} in {int(missing.sum())} of '
                 f'{len(table)} rows: {shown}')
  if lines:
    table[NOTES] = notes
  return table, lines
