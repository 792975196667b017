"""The debug picture (eva_ros.runtime.debug_image): known bins, known colours, the ball
circle where the detection is; no ROS."""

from __future__ import annotations

import numpy as np
import pytest

from eva_ros.runtime.debug_image import (
    GREY,
    OFF_COLOUR,
    ON_COLOUR,
    DebugView,
    render_debug_image,
)

SIZE = 80


def frame_with(*bins):
    """An 80 x 80 event frame, 0 but at (row, col, value) ``bins``."""
    f = np.zeros((SIZE, SIZE), np.float32)
    for row, col, value in bins:
        f[row, col] = value
    return f


def block(picture, row, col, scale=4, x0=0):
    """The scale x scale pixels of bin (row, col) in the panel starting at column x0."""
    return picture[row * scale:(row + 1) * scale, x0 + col * scale:x0 + (col + 1) * scale]


def test_on_and_off_bins_are_their_colours_at_their_place_on_grey():
    picture = render_debug_image(frame_with((10, 20, 1.0), (30, 40, -0.5)))
    assert picture.shape == (320, 320, 3) and picture.dtype == np.uint8
    assert np.all(block(picture, 10, 20) == ON_COLOUR)  # rows 40..43, columns 80..83
    assert np.all(block(picture, 30, 40) == OFF_COLOUR)  # -0.5 * gain 4: saturated
    # their neighbours, and a bin with no event, are grey
    for row, col in ((10, 21), (11, 20), (9, 20), (30, 39), (60, 60)):
        assert np.all(block(picture, row, col) == GREY), (row, col)


def test_a_weak_bin_blends_into_grey_and_a_stack_draws_its_last_window():
    # 1/16 (one net event of full scale 16) at gain 4: a quarter of the way to the colour
    stack = np.stack([frame_with((50, 50, -1.0)), frame_with((50, 50, 1 / 16))])
    picture = render_debug_image(stack)
    expected = [round(128 + 0.25 * (c - 128)) for c in ON_COLOUR]  # 160, 136, 96
    assert np.all(block(picture, 50, 50) == expected)


def test_the_rgb_frame_is_beside_the_events_as_the_model_got_it():
    rgb = np.full((3, SIZE, SIZE), -1.0, np.float32)  # black
    rgb[0, 50, 5] = 1.0  # one red pixel
    rgb[:, 60, 70] = 0.0  # one mid-grey pixel
    picture = render_debug_image(frame_with(), np.concatenate([-rgb, rgb]))  # 2 stacked
    assert picture.shape == (320, 640, 3)
    assert np.all(block(picture, 50, 5, x0=320) == (255, 0, 0))
    assert np.all(block(picture, 60, 70, x0=320) == (128, 128, 128))
    assert np.all(block(picture, 40, 40, x0=320) == (0, 0, 0))
    assert np.all(block(picture, 50, 5) == GREY)  # the event panel is untouched


@pytest.mark.parametrize('sensor, scale', [((320, 320), 4), ((640, 640), 4), ((320, 320), 2)])
def test_the_ball_circle_is_drawn_where_the_detection_is(sensor, scale):
    u, v, r = 199.5, 179.5, 30.0  # a pixel boundary of a 320 sensor: exact at any scale
    picture = render_debug_image(frame_with(), ball=(u, v, r), sensor_size=sensor,
                                 scale=scale)
    k = SIZE * scale / sensor[0]  # picture px per sensor px
    centre = ((u + 0.5) * k - 0.5, (v + 0.5) * k - 0.5)
    green = (picture[..., 1] > 200) & (picture[..., 0] < 100) & (picture[..., 2] < 100)
    green[:24] = False  # the text line
    ys, xs = np.nonzero(green)
    assert xs.size > 20
    dist = np.hypot(xs - centre[0], ys - centre[1])
    assert np.all(np.abs(dist - r * k) <= 1.5)
    assert abs(xs.mean() - centre[0]) < 1.0 and abs(ys.mean() - centre[1]) < 1.0


def test_no_ball_no_circle_and_the_prediction_is_written():
    none = render_debug_image(frame_with())
    said = render_debug_image(frame_with(), collision=(0.1, -0.2, 0.25))
    assert not np.any((none[..., 1] > 200) & (none[..., 0] < 100))
    text_rows = slice(0, 20)
    assert np.any(none[text_rows] == 255) and np.any(said[text_rows] == 255)
    assert not np.array_equal(none[text_rows], said[text_rows])  # different words
    assert np.all(said[24:] == GREY)  # nothing else drawn
    # a non-finite detection (an int8 graph's) draws no circle
    nan = render_debug_image(frame_with(), ball=(np.nan, 1.0, 2.0), sensor_size=(320, 320))
    assert np.array_equal(nan, none)


def test_a_view_renders_its_fields():
    view = DebugView(5, 'event_camera_optical_frame', frame_with((40, 40, 1.0)),
                     np.zeros((3, SIZE, SIZE), np.float32), (100.0, 100.0, 10.0), (320, 320),
                     (0.0, 0.0, 0.1))
    picture = view.render()
    assert picture.shape == (320, 640, 3)
    assert np.all(block(picture, 40, 40) == ON_COLOUR)


def test_bad_inputs_say_what_is_wrong():
    with pytest.raises(ValueError, match=r'event frame of shape \(80,\)'):
        render_debug_image(np.zeros(80))
    with pytest.raises(ValueError, match=r'RGB frame of shape \(2, 80, 80\)'):
        render_debug_image(frame_with(), np.zeros((2, SIZE, SIZE)))
    with pytest.raises(ValueError, match='a ball needs the sensor size'):
        render_debug_image(frame_with(), ball=(1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match='scale 0 must be at least 1'):
        render_debug_image(frame_with(), scale=0)
