from glob import glob

from setuptools import find_packages, setup

package_name = 'uav_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.yaml')),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')
         + glob('config/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    extras_require={'test': ['pytest']},   # colcon test runs test/ with pytest
    maintainer='Uavrl maintainers',
    maintainer_email='maintainers@users.noreply.uavrl.example',
    description=('Topic contract of the uav_rl graph (names, QoS, frames, conversions), the '
                 'launcher, the driver contract check, node entry helpers.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'launch = uav_common.launcher:main',
            'dds_profile = uav_common.dds_profile:main',
            'demo_talker = uav_common.demo:talker_main',
            'demo_listener = uav_common.demo:listener_main',
            'contract_check = uav_common.contract_check:main',
        ],
    },
)
