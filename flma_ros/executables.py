"""
Executables of flma_ros: name -> ``module:function``.

Pure data, read by setup.py (console scripts, ``ros2 run flma_ros <exe>``)
and by ``python -m flma_ros <exe>``.
"""

EXECUTABLES = {
    'model_demo': 'flma_ros.tools.model_demo:main',
    'reproduce': 'flma_ros.tools.reproduce.cli:main',
    'plant': 'flma_ros.ros.nodes.plant:main',
    'controller': 'flma_ros.ros.nodes.controller:main',
    'monitor': 'flma_ros.ros.nodes.monitor:main',
    'bringup': 'flma_ros.ros.nodes.bringup:main',
    'control_node': 'flma_ros.ros.nodes.control_node:main',
    'analyze': 'flma_ros.tools.analyze.cli:main',
    'design': 'flma_ros.tools.design:main',
    'sweep': 'flma_ros.tools.sweep.cli:main',
}
