<?xml version='1.0' encoding='UTF-8'?>
<!-- hpsctl's PlotJuggler layout (File, Load layout). It plots the series of the CSV that hpsctl export writes
     for PlotJuggler (time column: time_s) and, by the same names, of an MCAP opened with PlotJuggler's MCAP
     loader (docs/log-format.md, "PlotJuggler"). -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="roll and fins" containers="1">
   <Container>
    <DockSplitter orientation="-" count="3" sizes="0.4;0.3;0.3">
     <DockArea name="roll, deg">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" bottom="-10" top="10"/>
       <limitY/>
       <curve name="/roll/roll_deg" color="#1f77b4"/>
       <curve name="/roll/true_roll_deg" color="#7f7f7f"/>
      </plot>
     </DockArea>
     <DockArea name="roll rate and its setpoint, deg/s">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" bottom="-10" top="10"/>
       <limitY/>
       <curve name="/roll/roll_rate_dps" color="#1f77b4"/>
       <curve name="/roll/rate_setpoint_dps" color="#ff7f0e"/>
      </plot>
     </DockArea>
     <DockArea name="fins and the command limit, deg">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" bottom="-20" top="20"/>
       <limitY/>
       <curve name="/fins/port_deg" color="#d62728"/>
       <curve name="/fins/starboard_deg" color="#2ca02c"/>
       <curve name="/fins/delta_deg" color="#9467bd"/>
       <curve name="/fins/command_limit_deg" color="#7f7f7f"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="imu and link" containers="1">
   <Container>
    <DockSplitter orientation="-" count="3" sizes="0.34;0.33;0.33">
     <DockArea name="gyro, rad/s">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" bottom="-1" top="1"/>
       <limitY/>
       <curve name="/imu/angular_velocity_rad_s/x" color="#1f77b4"/>
       <curve name="/imu/angular_velocity_rad_s/y" color="#ff7f0e"/>
       <curve name="/imu/angular_velocity_rad_s/z" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="acceleration, m/s2">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" bottom="-12" top="12"/>
       <limitY/>
       <curve name="/imu/linear_acceleration_m_s2/y" color="#ff7f0e"/>
       <curve name="/imu/linear_acceleration_m_s2/z" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="link: samples/s and loss %">
      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
       <range left="0" right="1" bottom="0" top="120"/>
       <limitY/>
       <curve name="/link/samples_per_s" color="#1f77b4"/>
       <curve name="/link/loss_pct" color="#d62728"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
</root>
