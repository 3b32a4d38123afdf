"""The LCVN-Uni prompt: the released template (``scripts/prompt_builder.py::build_instruction_prompt``).

``release_prompt`` renders the released text verbatim: a fixed task header and rules, the value
ranges, ``Start Observation: <image>``, ``Current Observation: <image>``, the start pose line, the
instruction and the output-format note (whose example ``<dx_bin_10>`` does not match the real token
format; kept as released). The target of one step is ``"<action text> <image>"``, where the action
text is ``Move by dx: <..>, dy: <..>, dyaw: <..>`` or ``Stop`` (``ActionBinTokenizer.action_text``).

``PromptConfig`` makes it configurable: ``template="compact"`` keeps only the observation and
instruction lines (the header is the same for every sample, and the benchmark's start pose is always
0, so a tiny model learns nothing from them but pays for their ~450 tokens); ``context_frames=2``
adds a ``Previous Observation: <image>`` line before the current one (the release has the k = 1
form only; this is the benchmark's k = 2); ``use_instruction=False`` drops the instruction line
(the "without language" ablation).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from lcvn_bench.errors import ConfigError

IMAGE = "<image>"

_HEADER = (
    "Task: Integrated Navigation Prediction (Action and Observation from Instruction)\n"
    "Description: Based on the current first-person observation, starting point observation and "
    "coordinate, and a given navigation instruction, perform an integrated prediction of the next "
    "navigation step. This involves reasoning about the optimal action to follow the instruction and "
    "simultaneously visualizing the resulting first-person view as a single, seamless process where the "
    "action directly causes the visual change.\n\n"
    "1. If the instruction is completed or the goal is reached, output the command 'Stop'. Otherwise, "
    "define the move using three components:\n"
    "    - dx: displacement along the agent's facing direction,\n"
    "    - dy: displacement perpendicular to the facing direction,\n"
    "    - dyaw: change in heading angle (i.e., how much the agent rotates).\n"
    "2. All components are discretized into bin tokens: for example,\n"
    "    - `dx pos bin 02`: dx = +0.02 meters,\n"
    "    - `dy neg bin 23`: dy = -0.23 meters,\n"
    "    - `dyaw pos bin 26`: counterclockwise rotation of +0.26 radians.\n"
    "3. Spatial Interpretation: Understanding these values is key to predicting the next image.\n"
    "    - The magnitude of [dx, dy] reflects how far the agent moves in this step \u2014 larger values "
    "indicate greater positional shift, leading to larger visual changes.\n"
    "    - dyaw controls the agent's rotation (change in heading). A positive dyaw indicates a left turn "
    "(counter-clockwise), while a negative dyaw indicates a right turn (clockwise).\n"
)

_OUTPUT_FORMAT = (
    "Required Output Format:\n"
    "Your output must contain the action text first, and then be IMMEDIATELY followed by the predicted "
    "image itself.\n"
    "Example of the TEXT PART: 'Move by dx: <dx_bin_10>, dy: <dy_bin_00>, dyaw: <dyaw_bin_05>'"
)


def start_pose_text(pose: Sequence[float]) -> str:
    """The released start-pose line (with its trailing newline): ``Starting Point Coordinate: x=..``."""
    x, y, yaw = (float(v) for v in pose[:3])
    return f"Starting Point Coordinate: x={x:.3f}, y={y:.3f}, yaw={yaw:.3f}\n"


def _full_prompt(
    dxy_range: tuple[float, float], dyaw_range: tuple[float, float], observations: str, pose: str, instr: str
) -> str:
    return (
        _HEADER
        + "4. Value Ranges: The numeric values for the move components fall within these ranges:\n"
        + f"    - Range of dx, dy: [{dxy_range[0]:.2f}, {dxy_range[1]:.2f}]\n"
        + f"    - Range of dyaw: [{dyaw_range[0]:.2f}, {dyaw_range[1]:.2f}]\n\n"
        + "Inputs:\n"
        + observations
        + f"{pose}\n"
        + (instr + "\n" if instr else "")
        + _OUTPUT_FORMAT
    )


def release_prompt(
    start_pose_str: str,
    dxy_range: tuple[float, float],
    dyaw_range: tuple[float, float],
    instruction_str: str,
) -> str:
    """The released prompt, character for character (same argument order as the release)."""
    observations = f"- Start Observation: {IMAGE}\n- Current Observation: {IMAGE}\n"
    return _full_prompt(
        dxy_range, dyaw_range, observations, start_pose_str, f"Instruction: {instruction_str}.\n"
    )


@dataclass(frozen=True)
class PromptConfig:
    """Which prompt to build. ``release`` + k = 1 + instruction on is the released prompt exactly."""

    template: str = "release"  # "release" | "compact"
    context_frames: int = 1  # 1: start + current (the release); 2: start + previous + current
    use_instruction: bool = True

    def __post_init__(self) -> None:
        if self.template not in ("release", "compact"):
            raise ConfigError(f"prompt template must be 'release' or 'compact' (got {self.template!r})")
        if self.context_frames not in (1, 2):
            raise ConfigError(f"LCVN-Uni supports context_frames 1 or 2 (got {self.context_frames})")

    @property
    def images(self) -> int:
        """How many ``<image>`` placeholders the prompt has (start + context frames)."""
        return 1 + self.context_frames


def build_prompt(
    config: PromptConfig,
    *,
    start_pose: Sequence[float],
    dxy_range: tuple[float, float],
    dyaw_range: tuple[float, float],
    instruction: str,
) -> str:
    """The prompt of one step; its ``<image>`` placeholders are start, [previous,] current."""
    pose = start_pose_text(start_pose)
    observations = f"- Start Observation: {IMAGE}\n"
    if config.context_frames == 2:
        observations += f"- Previous Observation: {IMAGE}\n"
    observations += f"- Current Observation: {IMAGE}\n"
    instr = f"Instruction: {instruction}.\n" if config.use_instruction else ""
    if config.template == "compact":  # the inputs block without the start pose (always 0 in the start frame)
        return observations + instr
    return _full_prompt(dxy_range, dyaw_range, observations, pose, instr)


def target_text(action_text: str) -> str:
    """The released label text of one step: the action text, a space, the next frame's ``<image>``."""
    return f"{action_text} {IMAGE}"
