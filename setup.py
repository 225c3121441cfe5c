"""Install flma_ros as an ament_python package (colcon) or with pip."""

from glob import glob
import runpy

from setuptools import find_packages, setup

PACKAGE = 'flma_ros'
EXECUTABLES = runpy.run_path(f'{PACKAGE}/executables.py')['EXECUTABLES']

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', glob('config/*.yaml') + glob('config/*.xml')),
        (f'share/{PACKAGE}/urdf', glob('urdf/*')),
        (f'share/{PACKAGE}/launch', glob('launch/*.launch.py')),
        (f'share/{PACKAGE}/examples', glob('examples/*')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='flma_ros maintainers',
    maintainer_email='flma-ros@users.noreply.github.com',
    description='Robust feedback-linearization tracking control of a four-link manipulator arm.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
