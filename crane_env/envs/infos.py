"""Gymnasium's dict-of-arrays vector infos, from per-row dicts or from columns.

A vector env's ``infos`` holds, per key, an array over the rows and a
``_key`` mask of the rows that have the key (Gymnasium's
``VectorEnv._add_info``). :func:`stack_infos` builds it from one dict per
row; :func:`stack_columns` builds the same thing when most rows come as
columns (one array per key over all rows, as the vector env's batched
reward computes them) and only a few as dicts, without making a dict per row.
"""

from __future__ import annotations

import numpy as np

#: A column: values (N, ...) over all rows and the rows that have the key (None: every
#: column row has it); a nested dict of columns for a dict-valued key.
Column = tuple[np.ndarray, np.ndarray | None] | dict


def stack_infos(rows: list[dict]) -> dict:
    """Gymnasium's dict-of-arrays vector info (with ``_key`` masks) from per-row dicts.

    Equivalent to calling ``VectorEnv._add_info`` row by row, in one pass: the
    keys in the order of first appearance, the kind of each key's array from its
    first value that is not None (dict: nested, bool, int64 or float64 number,
    array: stacked, else object), zeros (False, None) where a row lacks the key.
    """
    n = len(rows)
    keys: dict[str, None] = {}
    for r in rows:
        keys.update(dict.fromkeys(r))
    out: dict = {}
    for k in keys:
        mask = np.array([k in r for r in rows])
        vals = [r.get(k) for r in rows]
        first = next(v for v in vals if v is not None)
        if isinstance(first, dict):
            out[k] = stack_infos([v if isinstance(v, dict) else {} for v in vals])
        elif isinstance(first, (bool, np.bool_)):
            out[k] = np.array([bool(v) if m else False for v, m in zip(vals, mask, strict=True)])
        elif isinstance(first, (int, float, np.integer, np.floating)) and not isinstance(
            first, bool
        ):
            dtype = np.int64 if isinstance(first, (int, np.integer)) else np.float64
            out[k] = np.array([v if m else 0 for v, m in zip(vals, mask, strict=True)], dtype=dtype)
        elif isinstance(first, np.ndarray):
            arr = np.zeros((n, *first.shape), dtype=first.dtype)
            for i, (v, m) in enumerate(zip(vals, mask, strict=True)):
                if m:
                    arr[i] = v
            out[k] = arr
        else:
            arr = np.full(n, None, dtype=object)
            for i, (v, m) in enumerate(zip(vals, mask, strict=True)):
                if m:
                    arr[i] = v
            out[k] = arr
        out["_" + k] = mask
    return out


def _row_keys(columns: dict[str, Column], i: int) -> tuple[str, ...]:
    """Keys of column row ``i``, in the columns' order."""
    return tuple(
        k for k, c in columns.items() if isinstance(c, dict) or c[1] is None or c[1][i]
    )


def stack_columns(
    n: int, columns: dict[str, Column], col_rows: np.ndarray, dict_rows: dict[int, dict]
) -> dict:
    """:func:`stack_infos` of N rows given partly as columns, partly as dicts.

    Row ``i`` with ``col_rows[i]`` is the dict ``{k: columns[k][0][i]}`` over the
    keys it has (``columns[k][1][i]``, or all), in the order of ``columns``, a
    nested dict for a nested column; row ``i`` in ``dict_rows`` is that dict
    (``dict_rows`` and ``col_rows`` are disjoint); every other row is empty.
    The result equals :func:`stack_infos` of those rows: same keys in the same
    order, same arrays and masks. The values of one key are of one kind over
    the rows (as the vector env's infos are).
    """
    col_rows = np.asarray(col_rows, dtype=bool)
    col_idx = np.flatnonzero(col_rows)
    c_first = int(col_idx[0]) if col_idx.size else n  # the first column row
    c_all = col_idx.size == n
    dict_items = sorted(dict_rows.items())
    # key order: each row adds its keys not seen before; of the column rows, only the
    # first of each pattern of optional keys can add any
    events = [(i, tuple(d)) for i, d in dict_items]
    if col_idx.size:
        opt = [c[1] for c in columns.values() if not isinstance(c, dict) and c[1] is not None]
        opt = [p for p in opt if np.asarray(p, dtype=bool)[col_idx].any()]
        if opt:
            bits = np.zeros(n, dtype=np.int64)
            for b, present in enumerate(opt):
                bits |= np.asarray(present, dtype=np.int64) << b
            _, first_of = np.unique(bits[col_idx], return_index=True)
            starts = col_idx[np.sort(first_of)].tolist()
        else:
            starts = [c_first]
        events += [(i, _row_keys(columns, i)) for i in starts]
        events.sort(key=lambda e: e[0])
    keys: dict[str, None] = {}
    for _, ks in events:
        keys.update(dict.fromkeys(ks))
    out: dict = {}
    for k in keys:
        c = columns.get(k) if col_idx.size else None
        if c is None:
            cm, ic = None, n
        elif isinstance(c, dict) or c[1] is None:
            cm, ic = col_rows, c_first
        else:
            cm = col_rows & np.asarray(c[1], dtype=bool)
            ic = int(np.argmax(cm)) if cm.any() else n
        mask = np.zeros(n, dtype=bool) if cm is None else cm.copy()
        drows = [(i, d[k]) for i, d in dict_items if k in d]
        for i, _ in drows:
            mask[i] = True
        # the first value that is not None, in row order, decides the kind
        idr = next((i for i, v in drows if v is not None), n)
        if ic < idr:
            first = c if isinstance(c, dict) else c[0][ic]
        else:
            first = next(v for i, v in drows if i == idr)
        if isinstance(first, dict):
            nested = isinstance(c, dict) and cm is not None
            out[k] = stack_columns(
                n,
                c if nested else {},
                cm if nested else np.zeros(n, dtype=bool),
                {i: (v if isinstance(v, dict) else {}) for i, v in drows},
            )
            out["_" + k] = mask
            continue
        convert = None
        if isinstance(first, (bool, np.bool_)):
            dtype, shape, convert = np.dtype(bool), (n,), bool
        elif isinstance(first, (int, float, np.integer, np.floating)):
            integer = isinstance(first, (int, np.integer))
            dtype, shape = np.dtype(np.int64 if integer else np.float64), (n,)
        elif isinstance(first, np.ndarray):
            dtype, shape = first.dtype, (n, *first.shape)
        else:
            dtype, shape = np.dtype(object), (n,)
        if c_all and cm is col_rows:  # every row a column row with the key: a copy
            arr = np.array(c[0], dtype=dtype)
        else:
            arr = np.full(n, None, object) if dtype.hasobject else np.zeros(shape, dtype=dtype)
            if cm is not None:
                arr[cm] = c[0][cm]
        for i, v in drows:
            arr[i] = convert(v) if convert is not None else v
        out[k] = arr
        out["_" + k] = mask
    return out
