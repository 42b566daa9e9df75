"""Arrow tables -> Python rows, fast: what :class:`~egotraj_data.loading.EgoTrajDataset` reads its rows with.

``datasets``' formatters cost ~1-3 ms a row on EgoTraj's nested array columns and cast float64 to float32;
these helpers read the Arrow data directly, keeping the stored dtypes.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def _is_list(t) -> bool:
    import pyarrow as pa

    return pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t)


def _list_column(c) -> list[Any]:
    """An Arrow list column (no nulls) -> one ndarray per row, nested fixed sizes as trailing dimensions."""
    import pyarrow as pa

    if pa.types.is_fixed_size_list(c.type):
        offsets = np.arange(len(c) + 1) * c.type.list_size
    else:
        offsets = c.offsets.to_numpy()
        offsets = offsets - offsets[0]  # a slice's offsets start where the slice does
    flat, dims = c.flatten(), []
    while _is_list(flat.type):
        if pa.types.is_fixed_size_list(flat.type):
            dims.append(flat.type.list_size)
        else:  # a variable-size inner list: one size for every row, or no common shape
            sizes = np.diff(flat.offsets.to_numpy())
            if not len(sizes) or (sizes != sizes[0]).any():
                return [np.asarray(v) for v in c.to_pylist()]
            dims.append(int(sizes[0]))
        flat = flat.flatten()
    values, inner = flat.to_numpy(zero_copy_only=False), int(np.prod(dims, dtype=int))
    return [values[offsets[j] * inner:offsets[j + 1] * inner].reshape(-1, *dims) for j in range(len(c))]


def plain(table):
    """The table with ``datasets``' Array2D / Array3D extension columns as their storage (nested lists).

    Zero-copy; the extension arrays' own conversions cost ~0.7 ms a row.
    """
    import pyarrow as pa

    if not any(isinstance(t, pa.ExtensionType) for t in table.schema.types):
        return table
    cols = [pa.chunked_array([ch.storage for ch in c.chunks], type=c.type.storage_type)
            if isinstance(c.type, pa.ExtensionType) else c for c in table.columns]
    return pa.table(cols, names=table.column_names)


def arrow_rows(table, large: frozenset[str] = frozenset()) -> list[dict[str, Any]]:
    """An Arrow table -> one ``{column: value}`` per row.

    One row: Python values (nested lists for small arrays, which the record converters make arrays of
    the schema's dtype), ndarrays for the ``large`` columns. More rows: converted a column at a time,
    arrays as ndarrays in the stored dtype (``datasets``' numpy formatter would cast float64 to float32).
    Nulls are ``None``.
    """
    table = plain(table)
    n, columns = table.num_rows, {}
    if n == 1:  # one to_pylist of the small columns costs less than converting column by column
        small = [c for c in table.column_names if c not in large]
        columns = {k: [v] for k, v in table.select(small).to_pylist()[0].items()}
    for name in table.column_names:
        if name in columns:
            continue
        c = table.column(name)
        c = c.chunk(0) if c.num_chunks == 1 else c.combine_chunks()
        if _is_list(c.type) and not c.null_count:
            columns[name] = _list_column(c)
        elif _is_list(c.type):
            columns[name] = [None if v is None else np.asarray(v) for v in c.to_pylist()]
        else:
            columns[name] = c.to_pylist()
    return [{name: values[j] for name, values in columns.items()} for j in range(n)]


def large_columns(table, limit: int = 1024) -> frozenset[str]:
    """List columns whose first row holds more than ``limit`` values (cheaper as ndarrays than as lists)."""
    out = set()
    for name in table.column_names:
        c = table.column(name).slice(0, 1)
        if not _is_list(c.type):
            continue
        c = c.combine_chunks()
        while _is_list(c.type):
            c = c.flatten()
        if len(c) > limit:
            out.add(name)
    return frozenset(out)
