from setuptools import setup

package_name = 'pneubot_admittance'

setup(
    name=package_name,
    version='0.2.0',
    packages=[package_name],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pneubot team',
    maintainer_email='team@pneubot.org',
    description='Admittance (position-based impedance) filter, task-space mapping and therapy trajectories of pneubot.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'admittance_node = pneubot_admittance.admittance_node:main',
            'trajectory_node = pneubot_admittance.trajectory_node:main',
            'assist_node = pneubot_admittance.assist_node:main',
        ],
    },
)
