from glob import glob

from setuptools import find_packages, setup

package_name = 'te_planner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='te_planner developers',
    maintainer_email='te-planner@example.com',
    description='Time-energy optimal trajectories along joint paths (Shiller 1994)',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'te_planner = te_planner.node:main',
        ],
    },
)
