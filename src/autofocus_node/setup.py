from setuptools import find_packages, setup

package_name = 'autofocus_node'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    # the data the nodes read, from the workspace's config/ (sem_core.paths.shipped)
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config',
         ['../../config/autofocus_node.yaml',
          '../../config/depth_control.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SEM robotics developers',
    maintainer_email='dev@sem-robotics.invalid',
    description='Autofocus and depth from focus on the SEM image',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'autofocus_node = autofocus_node.node:main',
            'depth_control = autofocus_node.depth_control_node:main',
        ],
    },
)
