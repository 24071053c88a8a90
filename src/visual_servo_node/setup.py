from setuptools import find_packages, setup

package_name = 'visual_servo_node'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    # the data the nodes read, from the workspace's config/ (sem_core.paths.shipped)
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config',
         ['../../config/visual_servo_node.yaml',
          '../../config/target_trajectory.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SEM robotics developers',
    maintainer_email='dev@sem-robotics.invalid',
    description='Visual servoing of the robot on SEM or optical images',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'visual_servo_node = visual_servo_node.node:main',
            'target_trajectory = visual_servo_node.trajectory_node:main',
        ],
    },
)
