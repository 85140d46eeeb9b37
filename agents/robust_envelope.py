"""The gait-equation envelope chosen without the winner's curse.

The grid (6,480 sets) and BO (12 x 110) search on single episodes, and a
single episode of a fast gait is one draw from a wide distribution. The
least-power set of a velocity bin is then, more often than not, a set whose
one episode was lucky: re-run from a start perturbed by 1e-3 rad, the
shipped envelope's gaits near 0.15 m/s lose a quarter of their velocity.

So the envelope is chosen in three steps (`select`):

  1. candidates: the TOP_CANDIDATES least-power sets of every velocity bin
     of the single-episode tables (the searches' ranking is only a filter);
  2. selection: each candidate on the selection replicates (seeds 1000..),
     and per bin the set with the least mean power among those whose mean
     velocity (in the chosen reading) falls in the bin;
  3. report: the chosen sets on the report replicates (seeds 0..K-1), fresh
     episodes that took no part in choosing them. Every figure of the
     envelope is a mean over these, with its interval.

TOP_CANDIDATES = 10 and SELECTION_REPLICATES = 4 are a cost choice: the
selection is what dominates (on the shipped tables 211 candidates x 4 =
844 episodes, against up to 400 for the two scales' reports), and it only
has to rank candidates; the report carries the intervals with the
protocol's full K. On the shipped tables a bin's eleventh least-power set
is already 9-19 % (median 17 %) above its best on single episodes.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from typing import Sequence

import numpy as np
import pandas as pd

from snake_suite.agents import gait, gait_engine
from snake_suite.protocol import envelope, evaluation, replicates

__all__ = ['TOP_CANDIDATES', 'SELECTION_REPLICATES', 'SELECTION',
    'candidates', 'ReplicatedEnvelope', 'select', 'PARAMETERS']

TOP_CANDIDATES = 10
SELECTION_REPLICATES = 4
SELECTION = replicates.Replicates(k=SELECTION_REPLICATES,
                                  first_seed=replicates.SELECTION_SEED)
PARAMETERS = tuple(gait.PARAMETER_COLUMNS[p] for p in gait.PARAMETERS)


def candidates(table: pd.DataFrame,
               bins: int | Sequence[float] = envelope.DEFAULT_BINS,
               top: int = TOP_CANDIDATES) -> pd.DataFrame:
  """The `top` least-power distinct sets of each velocity bin.

  Args:
    table: Single-episode result rows with the gait parameters (grid, BO).
    bins: As `envelope.lower_envelope`.
    top: Candidates per bin, >= 1.

  Returns:
    The parameter columns, `velocity_bin` and the rows' single-episode
    velocity_mps and power_w, bin by bin.
  """
  if not isinstance(top, (int, np.integer)) or top < 1:
    raise ValueError(f'top must be an integer >= 1, got {top!r}.')
  rows = envelope.valid_rows(table).reset_index(drop=True)
  edges = envelope.velocity_bin_edges(table, bins)
  rows = rows.drop_duplicates(list(PARAMETERS))
  inside = ((rows[envelope.VELOCITY] >= edges[0]) &
            (rows[envelope.VELOCITY] <= edges[-1])).to_numpy()
  rows = rows[inside].copy()
  rows['velocity_bin'] = np.digitize(rows[envelope.VELOCITY],
                                     edges[1:-1], right=True)
  best = (rows.sort_values([envelope.POWER, *PARAMETERS])
          .groupby('velocity_bin', sort=True).head(int(top)))
  return best.sort_values(['velocity_bin', envelope.POWER])[
      [*PARAMETERS, 'velocity_bin', envelope.VELOCITY,
       envelope.POWER]].reset_index(drop=True)


@dataclasses.dataclass
class ReplicatedEnvelope:
  """What `select` measured: every stage's rows, and the envelope."""

  edges: np.ndarray
  reading: str
  candidates: pd.DataFrame
  selection_rows: pd.DataFrame  # per candidate and selection seed.
  chosen: pd.DataFrame  # per bin: the set chosen, its selection means.
  report_rows: pd.DataFrame  # per chosen set and report seed.
  summary: pd.DataFrame  # per chosen set: report means and intervals.


def select(table: pd.DataFrame,
           bins: int | Sequence[float] = envelope.DEFAULT_BINS,
           top: int = TOP_CANDIDATES,
           selection: replicates.Replicates = SELECTION,
           report: replicates.Replicates = replicates.REPORT,
           reading: str = 'com_progress',
           steps: int = evaluation.EPISODE_STEPS,
           skip: int = evaluation.SKIP_STEPS,
           nthread: int = gait_engine.DEFAULT_THREADS,
           out_dir: str | os.PathLike | None = None,
           progress: bool = False) -> ReplicatedEnvelope:
  """The envelope of `table`'s gaits, chosen and reported on replicates.

  Args:
    table: The single-episode search tables (grid and BO together).
    bins, top: Candidates per velocity bin (`candidates`).
    selection, report: Disjoint replicate seeds to choose and to report on.
    reading: The velocity reading the envelope is binned in
      (`snake.VELOCITY_READINGS`): 'com_progress' (true progress) or
      'authors' (the paper's scale). The candidates come from the tables'
      true velocity either way; every reading is measured on replicates.
    steps, skip, nthread: The protocol and the engine's threads.
    out_dir: Resumable run folder: `selection/` and `report_<reading>/`
      hold each seed's rows (`gait_engine.evaluate_replicates`); a rerun
      reuses them, and another reading reuses the selection rows.
    progress: Progress bars.

  Raises:
    ValueError: Overlapping seeds, an unknown reading, or bad arguments.
  """
  column = evaluation.reading_column(reading)
  if set(selection.seeds) & set(report.seeds):
    raise ValueError(f'selection seeds {selection.seeds} and report seeds '
                     f'{report.seeds} overlap: the envelope would be '
                     'reported on the episodes it was chosen on.')
  folder = None if out_dir is None else pathlib.Path(out_dir)
  found = candidates(table, bins, top)
  # The same edges in every reading: the authors' reading runs at about
  # 0.75 of true velocity, so its top bins stay empty.
  edges = envelope.velocity_bin_edges(table, bins)
  protocol = dict(steps=steps, skip=skip, nthread=nthread, progress=progress)
  selection_rows = gait_engine.evaluate_replicates(
      found[list(PARAMETERS)], selection,
      out_dir=None if folder is None else folder / 'selection', **protocol)
  means = replicates.summarise_table(selection_rows, PARAMETERS)
  # lower_envelope bins on velocity_mps: put the reading there.
  ranked = means[[*PARAMETERS, 'diverged', envelope.POWER]].assign(
      **{envelope.VELOCITY: means[column]})
  chosen = envelope.lower_envelope(ranked[ranked['diverged'] == 0],
                                       bins=edges)
  report_rows = gait_engine.evaluate_replicates(
      chosen[list(PARAMETERS)], report,
      out_dir=None if folder is None else folder / f'report_{reading}',
      **protocol)
  summary = replicates.summarise_table(report_rows, PARAMETERS)
  if len(summary):  # none where no candidate moved forward in the reading.
    summary = summary.sort_values(column).reset_index(drop=True)
  return ReplicatedEnvelope(edges=edges, reading=reading, candidates=found,
                            selection_rows=selection_rows, chosen=chosen,
                            report_rows=report_rows, summary=summary)
