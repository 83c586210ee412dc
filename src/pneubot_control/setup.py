from setuptools import setup

package_name = 'pneubot_control'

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
    description=('Joint servo of pneubot: linearising element, PID with ISTE tuning, least-squares '
                 'identification, RST pole placement with demand filter, feed-forward force.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'servo_node = pneubot_control.servo_node:main',
        ],
    },
)
