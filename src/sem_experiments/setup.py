from glob import glob

from setuptools import find_packages, setup

package_name = 'sem_experiments'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    # the data the nodes read, from the workspace's config/ (sem_core.paths.shipped)
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config/calibration_experiment',
         sorted(glob('../../config/calibration_experiment/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SEM robotics developers',
    maintainer_email='dev@sem-robotics.invalid',
    description='The experiments of the papers on the simulated graph, over ROS, on top of the '
                'node packages.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sem_experiment = sem_experiments:main',
        ],
    },
)
