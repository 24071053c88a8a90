from glob import glob

from setuptools import find_packages, setup

package_name = 'sem_camera_node'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    # the data the nodes read, from the workspace's config/ (sem_core.paths.shipped)
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['../../config/sem_camera_node.yaml']),
        ('share/' + package_name + '/config/scenes', sorted(glob('../../config/scenes/*.yaml'))),
        ('share/' + package_name + '/config/optical', sorted(glob('../../config/optical/*.yaml'))),
    ],
    install_requires=['setuptools'],
    extras_require={'fibsem': ['fibsem==0.5.3']},
    zip_safe=True,
    maintainer='SEM robotics developers',
    maintainer_email='dev@sem-robotics.invalid',
    description='The SEM column',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sem_camera_node = sem_camera_node.node:main',
        ],
    },
)
