"""One UTC time stamp for run ids and for the {time} field of output names."""

import datetime as dt
import re

from flutterscope.adapters.publisher import default_run_id, utc_stamp
from flutterscope.cli.paths import check_output_path

STAMP = re.compile(r"\d{8}T\d{6}Z")


def parsed(stamp: str) -> dt.datetime:
    return dt.datetime.strptime(stamp, "%Y%m%dT%H%M%SZ").replace(tzinfo=dt.UTC)


def test_the_stamp_is_the_utc_time_now_to_the_second():
    before = dt.datetime.now(dt.UTC).replace(microsecond=0)
    stamp = utc_stamp()
    after = dt.datetime.now(dt.UTC)
    assert STAMP.fullmatch(stamp)
    assert before <= parsed(stamp) <= after  # UTC, not local time


def test_output_names_and_run_ids_carry_the_same_stamp(tmp_path):
    before = utc_stamp()
    path = check_output_path(tmp_path / "service-{time}.mcap", "--record")
    run_id = default_run_id("demo")
    after = utc_stamp()
    (in_name,) = STAMP.findall(path.name)
    (in_id,) = STAMP.findall(run_id)
    assert before <= in_name <= in_id <= after  # text order is time order
    assert path.name == f"service-{in_name}.mcap"
