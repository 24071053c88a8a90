from setuptools import find_packages, setup

package_name = 'sem_experiments'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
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
