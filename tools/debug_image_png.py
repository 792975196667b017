#!/usr/bin/env python3
"""Write docs/img/debug_image.png, the README's picture of ``~/debug_image``.

The bag's event packets and frames go, in recording order, through the predictor's
engine (:class:`eva_ros.runtime.engine.Engine`, as the node runs it, with
``publish_debug_image``), and the picture of the last window that has a detection and a
prediction still ahead (TTC > 0) is drawn by
:func:`eva_ros.runtime.debug_image.render_debug_image`, as the node draws it:

    .venv/bin/python tools/debug_image_png.py                       # bags/throw_000, track-fusion
    .venv/bin/python tools/debug_image_png.py --bag B --model M --out F.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from eva_ros.bag.reader import Bag
from eva_ros.errors import EvaError, user_error
from eva_ros.models.checkpoint import atomic_write
from eva_ros.nodes.demo import image_transport_of
from eva_ros.runtime.debug_image import DebugView
from eva_ros.runtime.engine import Engine, PredictorConfig, load_model
from eva_ros.topics import EVENTS, IMAGE_TRANSPORTS

ROOT = Path(__file__).resolve().parents[1]


def pick_view(bag: Path, model: str) -> DebugView | None:
    """The debug view of the last window of ``bag`` with a ball and a prediction still
    ahead (else the last window's), from the engine fed at the recorded times (the frames
    on the bag's image transport, raw or compressed)."""
    best = last = None
    with Bag(bag) as reader:
        transport = image_transport_of(reader)
        config = PredictorConfig(model=model, publish_debug_image=True, image_transport=transport,
                                 max_window_wait_ms=1000.0).validate()
        now = [0]
        engine = Engine(config, load_model(config), lambda _pred: None, lambda: now[0])
        for record in reader.records([EVENTS.name, IMAGE_TRANSPORTS[transport].name]):
            now[0] = record.timestamp
            if record.topic == EVENTS.name:
                engine.offer_packet(record.data)
            else:
                engine.offer_image(record.data)
            engine.step()
            view = engine.take_debug_view()
            if view is not None:
                last = view
                if view.ball is not None and view.collision is not None \
                        and view.collision[2] > 0:
                    best = view
    return best or last


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--bag', type=Path, default=ROOT / 'bags' / 'throw_000')
    p.add_argument('--model', default='track-fusion')
    p.add_argument('--out', type=Path, default=ROOT / 'docs' / 'img' / 'debug_image.png')
    ns = p.parse_args(argv)
    import cv2

    try:
        view = pick_view(ns.bag, ns.model)
    except EvaError as exc:
        return user_error('debug_image_png: error', exc)
    if view is None:
        print(f'debug_image_png: error: no window in {ns.bag}', file=sys.stderr)
        return 1
    ok, png = cv2.imencode('.png', cv2.cvtColor(view.render(), cv2.COLOR_RGB2BGR))
    assert ok
    atomic_write(ns.out, lambda f: f.write(png.tobytes()))
    print(f'{ns.out}: window stamped {view.stamp_ns} ns, ball {view.ball}, '
          f'prediction {view.collision}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
