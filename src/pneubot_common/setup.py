from setuptools import setup

package_name = 'pneubot_common'

setup(
    name=package_name,
    version='0.3.1',
    packages=[package_name],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pneubot team',
    maintainer_email='team@pneubot.org',
    description=('Pieces every pneubot node package shares: the safety supervisor and its config, the '
                 'velocity estimate, the round-trip timing, real-time scheduling; node_support, the one '
                 'rclpy-side module.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={'console_scripts': []},
)
