from setuptools import find_packages, setup

package_name = 'sem_dashboard'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    # the page itself (HTML, script, style) ships in the package: nothing is fetched
    package_data={package_name: ['static/*.html', 'static/*.js', 'static/*.css']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['../../config/sem_dashboard.yaml',
                                               '../../config/sem_foxglove_bridge.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='SEM robotics developers',
    maintainer_email='dev@sem-robotics.invalid',
    description='The lab page: the live SEM image, every node\'s status, curves and buttons '
                'for the jobs, in a browser on localhost.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sem_dashboard = sem_dashboard.node:main',
            'sem_foxglove_bridge = sem_dashboard.foxglove_bridge:main',
        ],
    },
)
