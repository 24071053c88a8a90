"""sem_core.image: the one image <-> array conversion."""

from types import SimpleNamespace

import numpy as np
import pytest

from sem_core.image import ImageError, array_to_fields, bin_down, binning_for, image_to_array


@pytest.mark.parametrize('encoding,dtype', [('mono8', np.uint8), ('mono16', np.uint16),
                                            ('32FC1', np.float32)])
def test_round_trip(encoding, dtype):
    rng = np.random.default_rng(1)
    arr = (rng.random((7, 11)) * 200).astype(dtype)
    fields = array_to_fields(arr, encoding)
    back = image_to_array(fields)
    assert back.dtype == dtype
    np.testing.assert_array_equal(back, arr)


def test_padded_rows_and_big_endian():
    arr = np.arange(12, dtype=np.uint16).reshape(3, 4)
    rows = [arr[r].astype('>u2').tobytes() + b'\xff\xff' for r in range(3)]
    msg = SimpleNamespace(height=3, width=4, encoding='mono16', is_bigendian=1, step=10,
                          data=b''.join(rows))
    np.testing.assert_array_equal(image_to_array(msg), arr)


@pytest.mark.parametrize('change,reason', [
    ({'encoding': 'rgb8'}, 'unsupported encoding'),
    ({'data': b'\x00' * 11}, 'data has 11 bytes'),
    ({'step': 3}, 'shorter than a row'),
    ({'height': 0}, 'empty image'),
])
def test_bad_images_are_refused(change, reason):
    msg = SimpleNamespace(height=3, width=4, encoding='mono8', is_bigendian=0, step=4,
                          data=b'\x00' * 12)
    for k, v in change.items():
        setattr(msg, k, v)
    with pytest.raises(ImageError, match=reason):
        image_to_array(msg)


def test_encoding_restriction():
    fields = array_to_fields(np.zeros((2, 2), np.float32), '32FC1')
    with pytest.raises(ImageError, match='accepted: mono8, mono16'):
        image_to_array(fields, encodings=('mono8', 'mono16'))


def test_bin_down_averages_whole_blocks_and_keeps_the_dtype():
    a = np.arange(7 * 9, dtype=np.uint16).reshape(7, 9) * 1000
    b = bin_down(a, 2)                     # the last row and column fill no block
    assert b.shape == (3, 4) and b.dtype == np.uint16
    assert b[0, 0] == round((0 + 1 + 9 + 10) * 1000 / 4)
    assert bin_down(a, 1) is a
    assert binning_for(512, 384, 200) == 3 and binning_for(512, 512, 512) == 1
    assert binning_for(1024, 100, 512) == 2
    with pytest.raises(ValueError):
        bin_down(a, 10)
    with pytest.raises(ValueError):
        bin_down(np.zeros((4, 4, 3), np.uint8), 2)
