"""The MCAP file layer of uav_bag (pure, no ROS process): the library's writer with the
project's chunk closing, and the scan of files cut short."""
import pytest

from uav_bag.errors import BagWriteError, CorruptBagError
from uav_bag.mcap_file import has_footer, McapFileWriter, scan, ScanResult
from uav_bag.writer import WriterConfig

STRING = b'\x00\x01\x00\x00\x02\x00\x00\x00a\x00'      # CDR of std_msgs/String 'a'


def _file(path, messages, chunk_size=256):
    w = McapFileWriter(str(path), chunk_size=chunk_size, chunk_max_age_s=10.0)
    sid = w.add_schema('std_msgs/msg/String', 'ros2msg', b'string data\n')
    cid = w.add_channel('/s', sid, 'cdr', {'offered_qos_profiles': ''})
    for i in range(messages):
        w.write(cid, 1000 + i, 1000 + i, STRING, sequence=i)
    return w


def test_closed_chunks_are_on_disk_and_a_finished_file_reads_whole(tmp_path):
    path = tmp_path / 'a.mcap'
    w = _file(path, 50)                       # 41 bytes a message: a chunk every 7
    res = ScanResult(str(path))
    got = [m.log_time for m in scan(str(path), res)]
    assert got == list(range(1000, 1000 + len(got))) and 0 < len(got) < 50
    assert not res.complete and res.chunks == len(got) // 7 and not has_footer(str(path))
    w.close()
    res = ScanResult(str(path))
    assert [m.sequence for m in scan(str(path), res)] == list(range(50))
    assert res.complete and res.channels[1].topic == '/s' and has_footer(str(path))
    assert res.profile == 'ros2'


def test_a_file_cut_inside_a_chunk_yields_every_earlier_chunk(tmp_path):
    path = tmp_path / 'b.mcap'
    _file(path, 70).close()
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    res = ScanResult(str(cut))
    got = list(scan(str(cut), res))
    assert 0 < len(got) < 70 and len(got) % 7 == 0
    assert res.trailing_bytes > 0 and 'byte' in res.problem and not res.complete


def test_bad_input_is_named(tmp_path):
    path = tmp_path / 'c.mcap'
    _file(path, 1).close()
    with pytest.raises(BagWriteError, match='refusing to overwrite'):
        McapFileWriter(str(path))
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    with pytest.raises(CorruptBagError, match='junk.mcap is not an MCAP file'):
        list(scan(str(junk)))
    with pytest.raises(ValueError, match='compression'):
        WriterConfig(compression='gzip')
