"""
Executables of flma_ros: name -> ``module:function``.

Pure data, read by setup.py (console scripts, ``ros2 run flma_ros <exe>``)
and by ``python -m flma_ros <exe>``.
"""

EXECUTABLES = {
    'model_demo': 'flma_ros.demo:main',
    'reproduce': 'flma_ros.reproduce:main',
    'plant': 'flma_ros.nodes.plant:main',
    'controller': 'flma_ros.nodes.controller:main',
    'monitor': 'flma_ros.nodes.monitor:main',
    'bringup': 'flma_ros.nodes.bringup:main',
    'analyze': 'flma_ros.analysis:main',
    'design': 'flma_ros.design:main',
}
