"""The 2D grid navigation task of Hussein et al. 2017, §5.1 (Fig. 2, Fig. 10)."""
from __future__ import annotations

import operator
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces

from navsuite.envs.digit_font import number_images, render_number
from navsuite.envs.options import check_action_repeat, check_privileged

LEFT, RIGHT, FORWARD, BACK = 0, 1, 2, 3
NO_ACTION = -1
"""What the teacher answers on the target cell, where no move is optimal (the episode is over)."""

_MOVES: tuple[tuple[int, int], ...] = ((0, -1), (0, 1), (1, 0), (-1, 0))
"""(row, column) change of each action; row 0 is the bottom row, so FORWARD is +1 row."""

_WHITE = np.array([255, 255, 255], dtype=np.uint8)
_INK = np.array([90, 90, 90], dtype=np.uint8)
_LINE = np.array([170, 170, 170], dtype=np.uint8)
_TARGET = np.array([60, 200, 90], dtype=np.uint8)
_AGENT = np.array([40, 90, 230], dtype=np.uint8)


class GridNavEnv(gymnasium.Env):
    """Grid navigation from images of cell numbers (Hussein et al. 2017, §5.1, Fig. 2).

    **Description.** The agent walks on an N×N grid (the paper uses 5×5, 15×15 and 30×30) and must
    reach a target cell. It sees only an image of the number of the cell it stands on, so it has
    to learn the grid's layout from raw pixels. The task is static (the same actions always give
    the same trajectory) and rewards are sparse: nothing positive arrives before the target, which
    on 30×30 is 57 steps away by the shortest path from the default start — the point of the
    paper's comparison of imitation with DQN/A3C (Fig. 10).

    Cells are numbered 1..N² row by row from the bottom-left, as in Fig. 2: cell 1 is bottom-left,
    cell N bottom-right, cell N² top-right.

    **Actions.** ``Discrete(4)``: 0 LEFT (−1 column), 1 RIGHT (+1 column), 2 FORWARD (up, +1 row),
    3 BACK (down, −1 row). Anything else (7, −1, 1.0, ``True``) raises ``ValueError``.

    **Observation.** ``Box(0, 255, (84, 84, 1), uint8)``: the current cell's number in white on
    black, centred, as large as it fits (a 5×7 bitmap font, see :mod:`navsuite.envs.digit_font`).
    All N² images are built once per grid size and shared, so a step is an array lookup.

    **Rewards.** +1 and ``terminated=True`` on reaching the target; −1 for an action that would
    leave the grid (the agent stays put, as in the paper); 0 otherwise. The episode's step limit is
    the task's ``max_episode_steps`` from registration (100 / 300 / 600), giving ``truncated``.

    **Teacher.** :meth:`teacher_action` is the deterministic optimal policy used for the paper's
    demonstrations. Its rule: fix the row first (FORWARD/BACK), then the column (LEFT/RIGHT). Each
    move cuts the Manhattan distance by one, so episodes take exactly that many steps.

    **Info.** Every ``reset`` and ``step`` returns ``cell`` (current cell number), ``is_success``
    (on the target), ``frames`` (moves made: ``action_repeat`` or fewer, 0 at reset) and, with
    ``privileged=True`` (the default), ``teacher_action`` (the teacher's action for the new state,
    ``-1`` on the target).

    **Arguments** (keyword-only).

    - ``size``: N, at least 2.
    - ``start``: start cell number, default 1 (bottom-left).
    - ``target``: target cell number, default N²−1 (top row, second from the right), which makes
      the shortest path 2(N−1)−1 steps: 7 on 5×5, 27 on 15×15, 57 on 30×30 as in the paper.
    - ``random_start``: draw the start uniformly from the cells other than the target at each
      reset, from ``self.np_random`` (so ``reset(seed=...)`` repeats it).
    - ``render_mode``: ``None`` or ``"rgb_array"`` (the whole grid, target green, agent blue).
    - ``action_repeat``: moves per step, rewards summed, stopping on the target (as the MuJoCo
      envs' option; the paper's grid runs use 1).
    - ``privileged``: put the teacher's action in ``info`` (default ``True``).

    ``reset(options={"start": s, "target": t})`` overrides start and/or target for one episode.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}
    action_names = ("LEFT", "RIGHT", "FORWARD", "BACK")

    def __init__(
        self,
        *,
        size: int,
        start: int | None = None,
        target: int | None = None,
        random_start: bool = False,
        render_mode: str | None = None,
        action_repeat: int = 1,
        privileged: bool = True,
    ) -> None:
        self.action_repeat = check_action_repeat(action_repeat)
        self.privileged = check_privileged(privileged)
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 2:
            raise ValueError(f"size must be an integer >= 2, got {size!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.size = int(size)
        self.num_cells = self.size * self.size
        self.default_start = self._check_cell("start", 1 if start is None else start)
        self.default_target = self._check_cell("target", self.num_cells - 1 if target is None else target)
        self._check_distinct(self.default_start, self.default_target)
        self.random_start = bool(random_start)
        self.render_mode = render_mode

        self.observation_space = spaces.Box(0, 255, (84, 84, 1), np.uint8)
        self.action_space = spaces.Discrete(4)
        self._images = number_images(self.num_cells)
        self._index = self.default_start - 1
        self._target_index = self.default_target - 1
        self._grid_background: np.ndarray | None = None

    # -- Gymnasium API ---------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options`` may override ``start`` and ``target`` for this one only."""
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"start", "target"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; valid: 'start', 'target'")
        target = self._check_cell("target", options.get("target", self.default_target))
        if "start" in options:
            start = self._check_cell("start", options["start"])
        elif self.random_start:
            start = self._random_cell_except(target)
        else:
            start = self.default_start
        self._check_distinct(start, target)
        self._index, self._target_index = start - 1, target - 1
        return self._images[self._index].copy(), self._info(frames=0)

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Move one cell (``action_repeat`` cells); bumping into the border costs −1 and leaves the
        agent in place."""
        d_row, d_col = _MOVES[self._check_action(action)]
        total, terminated = 0.0, False
        for frames in range(1, self.action_repeat + 1):
            row, col = divmod(self._index, self.size)
            row, col = row + d_row, col + d_col
            if 0 <= row < self.size and 0 <= col < self.size:
                self._index = row * self.size + col
                terminated = self._index == self._target_index
                total += 1.0 if terminated else 0.0
            else:
                total -= 1.0
            if terminated:
                break
        return self._images[self._index].copy(), total, terminated, False, self._info(frames)

    def render(self) -> np.ndarray | None:
        """The whole grid as an RGB image: numbered cells, target green, agent a blue disc."""
        if self.render_mode != "rgb_array":
            return None
        if self._grid_background is None:
            self._grid_background = self._draw_background()
        frame = self._grid_background.copy()
        self._fill_cell(frame, self._target_index, _TARGET)
        self._fill_cell(frame, self._index, _AGENT, self._disc())
        return frame

    # -- teacher and privileged state ------------------------------------------------------------

    def teacher_action(self) -> int:
        """An optimal action: close the row gap first (FORWARD/BACK), then the column gap.

        Returns ``NO_ACTION`` (−1) on the target, where the episode is over and no move is optimal.
        """
        row, col = divmod(self._index, self.size)
        target_row, target_col = divmod(self._target_index, self.size)
        if row != target_row:
            return FORWARD if target_row > row else BACK
        if col != target_col:
            return RIGHT if target_col > col else LEFT
        return NO_ACTION

    def privileged_state(self) -> dict[str, int]:
        """What the agent cannot see: current cell number, its row and column (0 = bottom/left), target."""
        row, col = divmod(self._index, self.size)
        return {"cell": self._index + 1, "row": row, "col": col, "target": self._target_index + 1}

    # -- pickling: the shared image cache is rebuilt, not serialised ------------------------------

    def __getstate__(self) -> dict[str, Any]:
        """Drop the 84x84 image table (up to 6.4 MB) and render cache; they are rebuilt on load."""
        state = self.__dict__.copy()
        del state["_images"]
        state["_grid_background"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._images = number_images(self.num_cells)

    # -- helpers ---------------------------------------------------------------------------------

    def _info(self, frames: int) -> dict[str, Any]:
        info = {"cell": self._index + 1, "is_success": self._index == self._target_index, "frames": frames}
        if self.privileged:
            info["teacher_action"] = self.teacher_action()
        return info

    def _check_action(self, action: Any) -> int:
        """The action as a Python int in 0..3; ``ValueError`` for anything else (bools included)."""
        if isinstance(action, (bool, np.bool_)):
            raise ValueError(f"action must be an integer in 0..3 {self.action_names}, got {action!r}")
        try:
            index = operator.index(action)
        except TypeError:
            raise ValueError(f"action must be an integer in 0..3 {self.action_names}, got {action!r}") from None
        if not 0 <= index < 4:
            raise ValueError(f"action must be an integer in 0..3 {self.action_names}, got {action!r}")
        return index

    def _check_cell(self, name: str, cell: Any) -> int:
        """``cell`` as an int in 1..N²; ``ValueError`` naming ``name`` otherwise."""
        if isinstance(cell, (bool, np.bool_)) or not isinstance(cell, (int, np.integer)):
            raise ValueError(f"{name} must be an integer cell number, got {cell!r}")
        if not 1 <= cell <= self.num_cells:
            raise ValueError(f"{name} must be a cell number in 1..{self.num_cells}, got {cell}")
        return int(cell)

    @staticmethod
    def _check_distinct(start: int, target: int) -> None:
        if start == target:
            raise ValueError(f"start and target must differ, both are cell {start}")

    def _random_cell_except(self, excluded: int) -> int:
        """A cell number drawn uniformly from all cells but ``excluded``."""
        cell = int(self.np_random.integers(1, self.num_cells))
        return cell + 1 if cell >= excluded else cell

    # -- rendering helpers -----------------------------------------------------------------------

    @property
    def _cell_px(self) -> int:
        """Cell side in the rendered frame: about 480 px in all, never too small for 3 digits."""
        return max(24, 480 // self.size)

    def _draw_background(self) -> np.ndarray:
        """White cells with their numbers in grey, separated by 1 px grey lines."""
        px, n = self._cell_px, self.size
        frame = np.empty((n * px + 1, n * px + 1, 3), dtype=np.uint8)
        frame[:] = _LINE
        for index in range(self.num_cells):
            ink = render_number(index + 1, px - 1, px - 1, margin=max(2, px // 10)) > 0
            top, left = self._cell_origin(index)
            frame[top : top + px - 1, left : left + px - 1] = np.where(ink[..., None], _INK, _WHITE)
        return frame

    def _cell_origin(self, index: int) -> tuple[int, int]:
        """Top-left pixel of a cell's interior; grid row 0 is drawn at the bottom."""
        row, col = divmod(index, self.size)
        return (self.size - 1 - row) * self._cell_px + 1, col * self._cell_px + 1

    def _disc(self) -> np.ndarray:
        """The agent marker: a centred disc covering most of a cell."""
        side = self._cell_px - 1
        yy, xx = np.mgrid[:side, :side] - (side - 1) / 2
        return yy**2 + xx**2 <= (0.35 * side) ** 2

    def _fill_cell(
        self, frame: np.ndarray, index: int, colour: np.ndarray, mask: np.ndarray | None = None
    ) -> None:
        """Paint a cell's background (inside ``mask``, if given) so its number stays readable."""
        top, left = self._cell_origin(index)
        side = self._cell_px - 1
        cell = frame[top : top + side, left : left + side]
        paint = np.all(cell == _WHITE, axis=-1)
        cell[paint if mask is None else paint & mask] = colour
