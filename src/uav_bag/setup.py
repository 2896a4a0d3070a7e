from glob import glob

from setuptools import find_packages, setup

package_name = 'uav_bag'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    extras_require={'test': ['pytest']},   # colcon test runs test/ with pytest
    maintainer='Uavrl maintainers',
    maintainer_email='maintainers@users.noreply.uavrl.example',
    description=('rosbag2-layout MCAP bags of the uav_rl graph through the mcap library: '
                 'recorder, player, reader, repair and the bag CLI.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder = uav_bag.recorder_node:main',
            'player = uav_bag.player_node:main',
            'bag = uav_bag.cli:main',
        ],
    },
)
