<?xml version='1.0' encoding='UTF-8'?>
<!-- aaal flight log (flight.mcap, JSON messages): PlotJuggler names fields topic/field -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab containers="1" tab_name="aaal flight">
   <Container>
    <DockSplitter count="5" orientation="-" sizes="0.2;0.2;0.2;0.2;0.2">
     <DockArea name="tracking error e_p [m]">
      <plot mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/aaal/tick/e_p_x"/>
       <curve color="#d62728" name="/aaal/tick/e_p_y"/>
       <curve color="#2ca02c" name="/aaal/tick/e_p_z"/>
      </plot>
     </DockArea>
     <DockArea name="logic state q">
      <plot mode="TimeSeries" style="Steps">
       <range bottom="0" left="0" right="1" top="2"/>
       <limitY/>
       <curve color="#9467bd" name="/aaal/tick/q"/>
      </plot>
     </DockArea>
     <DockArea name="tilt [deg] and thrust: controller vs sent">
      <plot mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/aaal/tick/cmd_thrust"/>
       <curve color="#ff7f0e" name="/aaal/tick/out_thrust"/>
       <curve color="#7f7f7f" name="/aaal/tick/tilt_deg"/>
      </plot>
     </DockArea>
     <DockArea name="carrier: estimate vs raw mocap">
      <plot mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/aaal/tick/p_t_x"/>
       <curve color="#17becf" name="/mocap/pad/p_enu_m[0]"/>
       <curve color="#d62728" name="/aaal/tick/p_t_y"/>
       <curve color="#e377c2" name="/mocap/pad/p_enu_m[1]"/>
      </plot>
     </DockArea>
     <DockArea name="follower: PX4's position (as the app got it) vs its own mocap">
      <plot mode="TimeSeries" style="Lines">
       <range bottom="0" left="0" right="1" top="1"/>
       <limitY/>
       <curve color="#1f77b4" name="/aaal/tick/p_f_x"/>
       <curve color="#17becf" name="/mocap/follower/p_enu_m[0]"/>
       <curve color="#d62728" name="/aaal/tick/p_f_y"/>
       <curve color="#e377c2" name="/mocap/follower/p_enu_m[1]"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad MCAP"/>
  <plugin ID="DataLoad CSV">
   <parameters time_axis="t_s" delimiter="0"/>
  </plugin>
 </Plugins>
</root>
