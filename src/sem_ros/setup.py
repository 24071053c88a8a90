from setuptools import find_packages, setup

package_name = 'sem_ros'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    # the data the nodes read, from the workspace's config/ (sem_core.paths.shipped)
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['../../config/sem_clock.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SEM robotics developers',
    maintainer_email='dev@sem-robotics.invalid',
    description='ROS 2 glue shared by the nodes: runner, parameters, status, clock, recorder, '
                'player, graph probe.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sem_record = sem_ros.recorder:main',
            'sem_replay = sem_ros.player:main',
            'sem_clock = sem_ros.clock:main',
            'semros = sem_ros.cli:main',
        ],
    },
)
