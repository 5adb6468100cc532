"""The search region the overlays show: where the frame's box was searched for."""

from __future__ import annotations

import math

import numpy as np

from hclt_cli.io.draw import GREY, draw_record
from hclt_cli.io.overlays import search_region
from hclt_cli.loop.record import FrameRecord


def record(detector: str, **fields: float) -> FrameRecord:
    return FrameRecord(frame=3, detector=detector, search_cx=50.0, search_cy=40.0, search_w=10.0,
                       search_h=10.0, **fields)


def test_an_fd_frame_shows_the_fds_search_and_an_rd_frame_the_rds():
    assert search_region(record("FD", fd_search_cx=100.0, fd_search_cy=60.0)) == (100.0, 60.0, 10.0, 10.0)
    assert search_region(record("RD", fd_search_cx=100.0, fd_search_cy=60.0)) == (50.0, 40.0, 10.0, 10.0)


def test_a_record_that_does_not_say_where_the_fd_searched_shows_the_rds_search():
    assert search_region(record("FD")) == (50.0, 40.0, 10.0, 10.0)  # a log written before the field
    assert search_region(FrameRecord(frame=3, detector="FD")) is None
    assert search_region(record("FD", fd_search_cx=math.nan, fd_search_cy=60.0)) == (50.0, 40.0, 10.0, 10.0)


def test_the_annotated_frame_draws_the_region_around_the_fds_search_centre():
    blank = np.zeros((120, 160, 3), np.uint8)
    out = draw_record(blank, record("FD", fd_search_cx=100.0, fd_search_cy=60.0))
    drawn = out.max(axis=2)
    assert (drawn[50, 95:106] >= 0.5 * max(GREY)).all()  # the top edge, 10 px above the FD's centre
    assert not drawn[50, 45:56].any()  # nothing where the RD's region's bottom edge would be
