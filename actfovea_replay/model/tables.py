"""Flat per-step tables (numeric columns only, so PlotJuggler and pandas read them as is)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from actfovea_replay.model.episode import Step


def step_row(step: Step, views: Sequence[str]) -> dict[str, int | float | bool | None]:
    """One flat row: times in ns, the executed action, chunk bookkeeping and image clocks."""
    row: dict[str, int | float | bool | None] = {
        "step": step.index,
        "t_ns": step.t_ns,
        "valid": step.valid,
    }
    for i, value in enumerate(step.action.action):
        row[f"action_{i}"] = float(value)
    chunk = step.chunk
    row["chunk_query_step"] = None if chunk is None else chunk.query_step
    row["chunk_log_ns"] = None if chunk is None else chunk.message.stamps.log_ns
    row["chunk_conditioning_stamp_ns"] = (
        None if chunk is None else chunk.message.conditioning_stamp_ns
    )
    row["chunk_horizon"] = None if chunk is None else chunk.message.horizon
    joints = step.joint_state
    row["joint_state_log_ns"] = None if joints is None else joints.stamps.log_ns
    row["joint_state_header_ns"] = None if joints is None else joints.stamps.header_ns
    if joints is not None and joints.valid:
        for name, position in zip(joints.names, joints.positions, strict=True):
            row[f"q_{name}"] = float(position)
    pose = step.ee_pose
    row["ee_pose_log_ns"] = None if pose is None else pose.stamps.log_ns
    for view in views:
        image = step.images.get(view)
        row[f"{view}_log_ns"] = None if image is None else image.stamps.log_ns
        row[f"{view}_header_ns"] = None if image is None else image.stamps.header_ns
    return row


def step_rows(
    steps: Iterable[Step], views: Sequence[str]
) -> list[dict[str, int | float | bool | None]]:
    """:func:`step_row` for every step."""
    return [step_row(step, views) for step in steps]
