"""The ``eva_ros`` command: one console script, one subcommand per tool.

Each subcommand lives in its own module and is imported only when used, so that
``eva_ros inspect`` does not pay for importing torch.
"""

import importlib
import os
import sys

# name -> (module, one-line help); each module has main(argv) -> int
COMMANDS = {
    'inspect': ('eva_ros.bag.inspect', 'summarise the content of a bag (like ros2 bag info)'),
    'simulate': ('eva_ros.sim.cli', 'write synthetic ball-throw recordings as ROS 2 bags'),
    'render': ('eva_ros.sim.render', 'render one recording as a PNG contact sheet'),
    'dataset': ('eva_ros.learn.dataset', 'build the cached training tensors from bags'),
    'train': ('eva_ros.learn.train', 'train an EVS, RGB or fusion model'),
    'evaluate': ('eva_ros.learn.evaluate', 'evaluate models by distance range (the paper table)'),
    'model-info': ('eva_ros.models.info', 'print parameters and FLOPs of the models'),
    'export': ('eva_ros.models.export', 'export a checkpoint to ONNX'),
    'cost': ('eva_ros.models.cost', 'print memory, BOPs and OPs of (compressed) models'),
    'int8': ('eva_ros.learn.int8', 'export a checkpoint to an integer (int8) ONNX graph'),
    'sequence': ('eva_ros.learn.sequence', 'train the learned sequence model (a GRU, for '
                 'comparison with the tracker)'),
    'compress-report': ('eva_ros.learn.reports', 'errors vs OPs of compressed models'),
    'demo': ('eva_ros.nodes.demo', 'replay a bag into the predictor and score it live'),
}


def _usage() -> str:
    lines = ['usage: eva_ros COMMAND [ARGS...]', '', 'commands:']
    lines += [f'  {name:<16} {text}' for name, (_, text) in COMMANDS.items()]
    lines += ['', "run 'eva_ros COMMAND --help' for the options of a command"]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Dispatch to a subcommand; return its exit code."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ('-h', '--help'):
        print(_usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f'eva_ros: unknown command {name!r}\n\n{_usage()}', file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    try:
        return int(module.main(rest) or 0)
    except BrokenPipeError:  # e.g. 'eva_ros inspect BAG | head': the reader left
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == '__main__':
    sys.exit(main())
