"""Bytes to model-ready windows: CDR fields, EVT3 / mono decoding, images, windows, pairing."""

from eva_ros._exports import lazy_exports

__all__, __getattr__ = lazy_exports(__name__, {
    'EventPacketFields': 'cdr', 'ImageFields': 'cdr', 'read_event_packet': 'cdr',
    'read_image': 'cdr', 'CompressedImageFields': 'cdr', 'read_compressed_image': 'cdr',
    'OutputWriter': 'cdr',
    'Evt3Counters': 'evt3', 'Evt3Decoder': 'evt3', 'Evt3Encoder': 'evt3',
    'decode_evt3': 'evt3', 'encode_evt3': 'evt3',
    'StreamDecoder': 'decode', 'decode_mono': 'decode', 'decode_legacy_array': 'decode',
    'ImageConfig': 'image', 'image_to_tensor': 'image', 'compressed_to_tensor': 'image',
    'EventTensorConfig': 'windows', 'Window': 'windows', 'WindowBuilder': 'windows',
    'OffsetEstimator': 'windows', 'FrameStack': 'windows',
    'Synchronizer': 'sync',
    'EventInput': 'input', 'InputParams': 'input', 'InputStats': 'input',
})
