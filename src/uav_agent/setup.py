from glob import glob

from setuptools import find_packages, setup

package_name = 'uav_agent'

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
    description=('Soft Actor-Critic agent of the uav_rl graph: observation, reward, curriculum, '
                 'SAC, trainer and policy nodes, evaluation.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'trainer = uav_agent.ros.trainer_node:main',
            'policy = uav_agent.ros.policy_node:main',
            'evaluate = uav_agent.evaluation.cli:main',
            'pid = uav_agent.ros.pid_node:main',
        ],
    },
)
