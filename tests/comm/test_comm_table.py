import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from callwm.comm.table import KeyTable

writes = st.lists(st.dictionaries(st.integers(-(2**40), 2**40), st.integers(-5, 5)), max_size=6)


@settings(max_examples=60, deadline=None)
@given(writes, st.lists(st.integers(-(2**40), 2**40), max_size=10))
def test_key_table_behaves_like_a_dict(batches, probe):
    table, ref = KeyTable(), {}
    for batch in batches:
        table.set(np.array(list(batch), np.int64), np.array(list(batch.values()), np.int64))
        ref.update(batch)
    keys = np.array(probe + list(ref), np.int64)
    assert table.get(keys, -9).tolist() == [ref.get(int(k), -9) for k in keys]
    assert len(table.keys) == len(ref)
