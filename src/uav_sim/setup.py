from glob import glob

from setuptools import find_packages, setup

package_name = 'uav_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*', 'data/**/*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    extras_require={'test': ['pytest']},   # colcon test runs test/ with pytest
    maintainer='Uavrl maintainers',
    maintainer_email='maintainers@users.noreply.uavrl.example',
    description=('PyBullet quadrotor world (thesis airframe, ten ultrasonic rangers, two '
                 'cameras, scenarios SC0-SC3) and the simulator node of the uav_rl topic '
                 'contract.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node = uav_sim.node:main',
        ],
    },
)
