from glob import glob

from setuptools import find_packages, setup

package_name = 'uav_encoder'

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
    description=('Convolutional autoencoder that compresses the two 64x64 camera images to 2x2 '
                 'codes: model, data generation, training, encoder node.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'encoder_node = uav_encoder.node:main',
            'generate_images = uav_encoder.cli:generate_entry',
            'train_encoder = uav_encoder.cli:train_entry',
            'encoder_report = uav_encoder.cli:report_entry',
            'encoder_ablation = uav_encoder.cli:ablation_entry',
        ],
    },
)
