from setuptools import find_packages, setup

package_name = 'robot_driver_node'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    # the data the nodes read, from the workspace's config/ (sem_core.paths.shipped)
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['../../config/robot_driver_node.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SEM robotics developers',
    maintainer_email='dev@sem-robotics.invalid',
    description='Driver of the 3P3R micro-robot (x, y, z stages, goniometer, rotation stage)',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'robot_driver_node = robot_driver_node.node:main',
        ],
    },
)
