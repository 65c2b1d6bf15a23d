#!/usr/bin/env python3
"""Opens an HPM dataset with pyarrow and numpy only (no HPM code) and checks it is what a
LeRobotDataset v3.0 reader expects: columns and dtypes against meta/info.json, episode
indices, contiguous global index, timestamp = frame_index / fps, the episodes table with
its per-episode statistics columns, meta/stats.json (quantiles included) against the data,
and Snappy compression. Exits non-zero naming the file, field and value on the first
problem.

    scripts/check_dataset.py DATASET_DIR [--fps N] [--episodes N]
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

LIST_STATS = ["min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99"]
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
# LeRobot's default tolerance between a timestamp and frame_index / fps.
TOLERANCE_S = 1e-4


class Bad(Exception):
    pass


def check(cond, where, field, problem):
    if not cond:
        raise Bad(f"{where}: field `{field}`: {problem}")


def column_values(table, name):
    """A column as a 2-D float64 array (rows × width)."""
    col = table.column(name).combine_chunks()
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
        width = len(col[0].as_py())
        return np.asarray(col.flatten().to_numpy(zero_copy_only=False), dtype=np.float64).reshape(
            -1, width
        )
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64).reshape(-1, 1)


def expected_type(feature):
    dtype, width = feature["dtype"], feature["shape"][0]
    scalar = {"float32": pa.float32(), "int64": pa.int64()}[dtype]
    return scalar if feature["names"] is None else pa.list_(scalar, width)


def check_stats(where, stats, values, count, rank_tolerance):
    """One feature's statistics (dict stat -> list) against its values (rows × width)."""
    check(list(stats["count"]) == [count], where, "count", f"{stats['count']}, expected [{count}]")
    width = values.shape[1]
    for stat in LIST_STATS:
        check(len(stats[stat]) == width, where, stat, f"{len(stats[stat])} values, expected {width}")
    lo, hi = values.min(axis=0), values.max(axis=0)
    check(np.array_equal(np.asarray(stats["min"]), lo), where, "min", f"{stats['min']} vs {lo}")
    check(np.array_equal(np.asarray(stats["max"]), hi), where, "max", f"{stats['max']} vs {hi}")
    mean, std = values.mean(axis=0), values.std(axis=0)
    scale = np.maximum(1.0, np.abs(values).max(axis=0))
    check(np.all(np.abs(np.asarray(stats["mean"]) - mean) <= 1e-9 * scale), where, "mean",
          f"{stats['mean']} vs {mean}")
    check(np.all(np.abs(np.asarray(stats["std"]) - std) <= 1e-9 * scale), where, "std",
          f"{stats['std']} vs {std}")
    qs = np.array([stats[q] for q in QUANTILES])
    check(np.all(np.diff(qs, axis=0) >= 0), where, "q01..q99", f"not ordered: {qs.tolist()}")
    if rank_tolerance is None:
        return
    for d in range(width):
        if hi[d] - lo[d] < 1e-6:
            check(np.all(np.abs(qs[:, d] - lo[d]) <= 1e-6), where, f"quantiles[{d}]",
                  f"{qs[:, d]} for a constant {lo[d]}")
            continue
        # LeRobot estimates quantiles from a 5000-bin histogram of [min, max]: an estimate
        # is exact to within its bin, so its rank is checked with a bin's slack either side
        # (values piled in one bin, as a gripper held still, would fail a bare rank test).
        slack = (hi[d] - lo[d]) / 5000
        for (key, q), value in zip(QUANTILES.items(), qs[:, d]):
            below = np.mean(values[:, d] < value - slack)
            at_or_below = np.mean(values[:, d] <= value + slack)
            check(below - rank_tolerance <= q <= at_or_below + rank_tolerance, where,
                  f"{key}[{d}]",
                  f"{value}: {below:.3f} of the values are below it and {at_or_below:.3f} "
                  f"at or below it (a histogram bin of slack), expected {q}")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--fps", type=int)
    parser.add_argument("--episodes", type=int)
    args = parser.parse_args()
    root = args.dataset

    info_path = root / "meta/info.json"
    info = json.loads(info_path.read_text())
    check(info["codebase_version"] == "v3.0", info_path, "codebase_version", info["codebase_version"])
    fps = info["fps"]
    check(isinstance(fps, int), info_path, "fps", f"{fps!r} is not an integer")
    if args.fps is not None:
        check(fps == args.fps, info_path, "fps", f"{fps}, expected {args.fps}")
    features = info["features"]

    episodes_path = root / "meta/episodes/chunk-000/file-000.parquet"
    episodes = pq.read_table(episodes_path)
    n = episodes.num_rows
    check(n == info["total_episodes"], episodes_path, "rows", f"{n} vs total_episodes {info['total_episodes']}")
    if args.episodes is not None:
        check(n == args.episodes, episodes_path, "rows", f"{n}, expected {args.episodes}")
    ep = episodes.to_pylist()
    check([e["episode_index"] for e in ep] == list(range(n)), episodes_path, "episode_index",
          [e["episode_index"] for e in ep])

    all_values = {name: [] for name in features}
    next_index = 0
    for e in ep:
        i = e["episode_index"]
        path = root / info["data_path"].format(chunk_index=e["data/chunk_index"], file_index=e["data/file_index"])
        meta = pq.ParquetFile(path).metadata
        for g in range(meta.num_row_groups):
            for c in range(meta.num_columns):
                chunk = meta.row_group(g).column(c)
                check(chunk.compression == "SNAPPY", path, chunk.path_in_schema, chunk.compression)
        table = pq.read_table(path)
        names = table.schema.names
        check(sorted(names) == sorted(features), path, "columns", f"{names} vs info.json {list(features)}")
        for name, feature in features.items():
            want = expected_type(feature)
            got = table.schema.field(name).type
            check(got == want, path, name, f"type {got}, expected {want}")
        rows = table.num_rows
        check(rows == e["length"], path, "num_rows", f"{rows}, episodes table says {e['length']}")
        cols = {name: column_values(table, name) for name in features}
        frame = cols["frame_index"][:, 0]
        check(np.array_equal(frame, np.arange(rows)), path, "frame_index", "not 0..length")
        check(np.all(cols["episode_index"][:, 0] == i), path, "episode_index", f"not all {i}")
        index = cols["index"][:, 0]
        check(np.array_equal(index, np.arange(next_index, next_index + rows)), path, "index",
              f"starts at {index[0]}, expected {next_index}, or not contiguous")
        check(e["dataset_from_index"] == next_index and e["dataset_to_index"] == next_index + rows,
              episodes_path, f"dataset_from/to_index row {i}",
              f"{e['dataset_from_index']}..{e['dataset_to_index']}")
        ts = cols["timestamp"][:, 0]
        worst = np.max(np.abs(ts - frame / fps))
        check(worst <= TOLERANCE_S, path, "timestamp", f"{worst:.2e} s from frame_index / fps ({fps})")
        for name in features:
            stats = {s: e[f"stats/{name}/{s}"] for s in LIST_STATS + ["count"]}
            check_stats(f"{episodes_path} row {i} stats/{name}", stats, cols[name], rows,
                        rank_tolerance=0.02 if rows >= 200 else None)
            all_values[name].append(cols[name])
        next_index += rows
    check(next_index == info["total_frames"], info_path, "total_frames", f"{info['total_frames']} vs {next_index} rows")

    stats_path = root / "meta/stats.json"
    stats = json.loads(stats_path.read_text())
    for name in features:
        values = np.concatenate(all_values[name])
        check_stats(f"{stats_path} {name}", stats[name], values, next_index, rank_tolerance=None)
        for key, q in QUANTILES.items():
            each = np.array([e[f"stats/{name}/{key}"] for e in ep])
            envelope = each.min(axis=0) if q <= 0.5 else each.max(axis=0)
            check(np.array_equal(np.asarray(stats[name][key]), envelope), stats_path, f"{name}.{key}",
                  "not LeRobot's merge of the episodes' quantiles")
    print(f"check_dataset: {root}: {n} episodes, {next_index} frames at {fps} fps, "
          f"{len(features)} features with statistics: ok (pyarrow {pa.__version__}, numpy {np.__version__})")


if __name__ == "__main__":
    try:
        main()
    except Bad as e:
        print(f"check_dataset: {e}", file=sys.stderr)
        sys.exit(1)
