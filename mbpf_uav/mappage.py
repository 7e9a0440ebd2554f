"""``plan --html`` / ``export --format html``: one self-contained map page of a plan, working offline.

A single HTML file with its data (JSON) and its script inline: no tiles, no
CDN, nothing fetched. The script draws an SVG in local metres (north up):
buildings and obstacles (grey; no-fly red and hatched), the fence
(inclusion dashed blue, exclusions red), rally points, the planned path,
the mission's waypoints labelled with the numbers QGroundControl shows, start
and goal, a scale bar and a north arrow; the pointer's latitude/longitude is
shown on hover. After drawing it writes what it drew (the screen position of
every path vertex, the bounds' corners and the waypoints) into ``#render-report`` and sets
``data-rendered="ok"`` on ``<html>`` (``data-errors`` holds any script error),
which is what the browser test reads.
"""

from __future__ import annotations

import html
import json
from typing import Any

import numpy as np

from mbpf_uav import mapscene


def _r(v: float) -> float:
    return round(float(v), 2)


def scene_data(scenario, result, plan) -> dict:
    """Everything the page draws, in ENU metres (rounded to 1 cm)."""
    world = scenario.world
    (x0, y0, _), (x1, y1, _) = world.bounds.min_m, world.bounds.max_m
    obstacles = []
    for ob in world.obstacles:
        fp = mapscene.footprint(ob)
        item = {"z": [_r(fp["z"][0]), _r(fp["z"][1])], "no_fly": bool(ob.no_fly)}
        if "polygon" in fp:
            item["polygon"] = [[_r(x), _r(y)] for x, y in fp["polygon"]]
        else:
            item["circle"] = [_r(v) for v in fp["circle"]]
        obstacles.append(item)
    fence = []
    for f in mapscene.fence_shapes(plan):
        d: dict[str, Any] = {"inclusion": f.inclusion}
        if f.polygon_m:
            d["polygon"] = [[_r(x), _r(y)] for x, y in f.polygon_m]
        else:
            assert f.center_m is not None  # a fence shape is a polygon or a circle
            d["circle"] = [_r(f.center_m[0]), _r(f.center_m[1]), _r(f.radius_m)]
        fence.append(d)
    path = np.asarray(result.stages[-1].points, float) if result.ok else np.zeros((0, 3))
    return {
        "name": scenario.name,
        "status": "ok" if result.ok else f"no safe path ({result.status.value})",
        "clearance_m": world.clearance_m,
        "bounds": [_r(x0), _r(y0), _r(x1), _r(y1)],
        "obstacles": obstacles,
        "fence": fence,
        "rally": [[_r(v) for v in p] for p in mapscene.rally_points(scenario, plan)],
        "path": [[_r(v) for v in p] for p in path],
        "waypoints": [{"n": w.number, "seq": w.seq, "cmd": w.command, "x": _r(w.enu_m[0]), "y": _r(w.enu_m[1]),
                       "z": _r(w.enu_m[2]), "lat": w.lat_deg, "lon": w.lon_deg} for w in mapscene.waypoints(plan)],
        "start": [_r(v) for v in scenario.start_m],
        "goal": [_r(v) for v in scenario.goal_m],
        "autopilot": plan.autopilot if plan is not None else scenario.vehicle.autopilot,
        "imports": [rep.summary() for rep in scenario.imports],
        "geo": mapscene.geo_fit(scenario.origin, world.bounds),
    }


_STYLE = """
body{font:13px sans-serif;margin:0;background:#fafafa;color:#222}
header{padding:6px 10px;background:#263238;color:#fff}
#wrap{position:relative}
svg{display:block;width:100%;height:calc(100vh - 60px);background:#fff}
#hover{position:absolute;right:8px;bottom:8px;background:rgba(255,255,255,.9);padding:3px 6px;border:1px solid #999;
font-family:monospace}
#legend{position:absolute;left:8px;top:8px;background:rgba(255,255,255,.9);padding:4px 8px;border:1px solid #999}
#legend span{display:inline-block;width:14px;height:10px;margin-right:4px;vertical-align:middle}
"""

_SCRIPT = r"""
(function(){
'use strict';
var errors=[];
window.addEventListener('error',function(e){errors.push(String(e.message));
  document.documentElement.setAttribute('data-errors',JSON.stringify(errors));});
var S=JSON.parse(document.getElementById('scene').textContent);
var NS='http://www.w3.org/2000/svg';
var svg=document.getElementById('map');
var b=S.bounds,w=b[2]-b[0],h=b[3]-b[1],pad=0.04*Math.max(w,h);
svg.setAttribute('viewBox',[b[0]-pad,-b[3]-pad,w+2*pad,h+2*pad].join(' '));
function el(tag,attrs,parent){var e=document.createElementNS(NS,tag);for(var k in attrs){e.setAttribute(k,attrs[k]);}
  (parent||svg).appendChild(e);return e;}
function pts(poly){return poly.map(function(p){return p[0]+','+(-p[1]);}).join(' ');}
var px=Math.max(w,h)/900; /* metres per nominal pixel, for marker and text sizes */
var defs=el('defs',{});
var hatch=el('pattern',{id:'hatch',width:8*px,height:8*px,patternUnits:'userSpaceOnUse',
  patternTransform:'rotate(45)'},defs);
el('rect',{width:8*px,height:8*px,fill:'#ef9a9a'},hatch);
el('line',{x1:0,y1:0,x2:0,y2:8*px,stroke:'#c62828','stroke-width':3*px},hatch);
el('rect',{x:b[0],y:-b[3],width:w,height:h,fill:'none',stroke:'#555','stroke-dasharray':'6 4',
  'vector-effect':'non-scaling-stroke',id:'bounds'});
var gObs=el('g',{id:'obstacles'});
S.obstacles.forEach(function(o,i){
  var a={fill:o.no_fly?'url(#hatch)':'#9e9e9e','fill-opacity':o.no_fly?0.8:0.6,stroke:o.no_fly?'#c62828':'#616161',
    'stroke-width':1,'vector-effect':'non-scaling-stroke','data-index':i};
  var e;
  if(o.polygon){a.points=pts(o.polygon);e=el('polygon',a,gObs);}
  else{a.cx=o.circle[0];a.cy=-o.circle[1];a.r=o.circle[2];e=el('circle',a,gObs);}
  var t=el('title',{},e);t.textContent='obstacles['+i+']'+(o.no_fly?' no-fly':'')+': '+o.z[0]+' to '+o.z[1]+' m';
});
var gF=el('g',{id:'fence'});
S.fence.forEach(function(f){
  var a={fill:f.inclusion?'none':'#e53935','fill-opacity':0.15,stroke:f.inclusion?'#1565c0':'#b71c1c',
    'stroke-width':2,'stroke-dasharray':f.inclusion?'10 5':'4 3','vector-effect':'non-scaling-stroke'};
  if(f.polygon){a.points=pts(f.polygon);el('polygon',a,gF);}
  else{a.cx=f.circle[0];a.cy=-f.circle[1];a.r=f.circle[2];el('circle',a,gF);}
});
var path=null;
if(S.path.length){path=el('polyline',{id:'path',points:pts(S.path),fill:'none',stroke:'#1b5e20','stroke-width':3,
  'vector-effect':'non-scaling-stroke','stroke-linejoin':'round'});}
var gR=el('g',{id:'rally'});
S.rally.forEach(function(p,i){
  var e=el('polygon',{points:[[p[0],p[1]+7*px],[p[0]+6*px,p[1]-5*px],[p[0]-6*px,p[1]-5*px]].map(function(q){
    return q[0]+','+(-q[1]);}).join(' '),fill:'#6a1b9a',stroke:'#fff','stroke-width':1,'vector-effect':'non-scaling-stroke'},gR);
  el('title',{},e).textContent='rally point '+(i+1)+': '+p[2]+' m above home';
  var t=el('text',{x:p[0]+8*px,y:-p[1]+4*px,'font-size':11*px,fill:'#6a1b9a'},gR);t.textContent='R'+(i+1);
});
var gW=el('g',{id:'waypoints'}),labels={};
S.waypoints.forEach(function(wp){
  var c=el('circle',{cx:wp.x,cy:-wp.y,r:5*px,fill:'#e65100',stroke:'#fff','stroke-width':1,
    'vector-effect':'non-scaling-stroke','data-n':wp.n},gW);
  el('title',{},c).textContent=wp.n+' '+wp.cmd+' (seq '+wp.seq+'): '+wp.lat.toFixed(7)+', '+wp.lon.toFixed(7)+', '+
    wp.z+' m';
  var key=Math.round(wp.x)+','+Math.round(wp.y);
  if(labels[key]){labels[key].textContent+=','+wp.n;return;}  /* items at one place share a label: 7,8 */
  var t=el('text',{x:wp.x+6*px,y:-wp.y-6*px,'font-size':12*px,'font-weight':'bold',fill:'#bf360c','data-n':wp.n},gW);
  t.textContent=String(wp.n);labels[key]=t;
});
[[S.start,'#2e7d32','start'],[S.goal,'#c62828','goal']].forEach(function(s){
  var e=el('rect',{x:s[0][0]-5*px,y:-s[0][1]-5*px,width:10*px,height:10*px,fill:s[1],id:s[2]});
  el('title',{},e).textContent=s[2]+': '+s[0].join(', ');
});
/* scale bar: a round length near a fifth of the width, bottom left */
var want=w/5,mag=Math.pow(10,Math.floor(Math.log10(want))),len=mag;
[1,2,5,10].forEach(function(k){if(k*mag<=want){len=k*mag;}});
var sx=b[0]+pad*0.2,sy=-b[1]+pad*0.6;
var gS=el('g',{id:'scale'});
el('rect',{x:sx,y:sy-3*px,width:len,height:6*px,fill:'#000'},gS);
var st=el('text',{x:sx,y:sy-6*px,'font-size':12*px},gS);st.textContent=(len>=1000?(len/1000)+' km':len+' m');
gS.setAttribute('data-length-m',len);
/* north arrow, top right: local north (ENU y) */
var nx=b[2]-pad*0.2,ny=-b[3]+pad*0.2;
var gN=el('g',{id:'north'});
el('polygon',{points:[[nx,ny-0*px],[nx+8*px,ny+26*px],[nx,ny+20*px],[nx-8*px,ny+26*px]].map(function(q){
  return q.join(',');}).join(' '),fill:'#000'},gN);
var nt=el('text',{x:nx-5*px,y:ny+42*px,'font-size':14*px,'font-weight':'bold'},gN);nt.textContent='N';
/* hover: latitude and longitude under the pointer */
var G=S.geo,hover=document.getElementById('hover');
function toGeo(x,y){var a=x/1e3,c=y/1e3,v=[1,a,c,a*a,a*c,c*c],la=G.lat0,lo=G.lon0;
  for(var i=0;i<6;i++){la+=G.lat[i]*v[i];lo+=G.lon[i]*v[i];}return [la,lo];}
function toLocal(ev){var p=svg.createSVGPoint();p.x=ev.clientX;p.y=ev.clientY;
  var q=p.matrixTransform(svg.getScreenCTM().inverse());return [q.x,-q.y];}
svg.addEventListener('mousemove',function(ev){var m=toLocal(ev),g=toGeo(m[0],m[1]);
  hover.textContent=g[0].toFixed(7)+', '+g[1].toFixed(7)+'  (x '+m[0].toFixed(1)+' m, y '+m[1].toFixed(1)+' m)';});
/* what was drawn, in screen pixels, for tests and for the curious */
function screen(x,y){var p=svg.createSVGPoint();p.x=x;p.y=-y;var q=p.matrixTransform(svg.getScreenCTM());
  return [Math.round(q.x*100)/100,Math.round(q.y*100)/100];}
var rep={path:S.path.map(function(p){return screen(p[0],p[1]);}),
  corners:[[b[0],b[1]],[b[2],b[1]],[b[2],b[3]],[b[0],b[3]]].map(function(p){return screen(p[0],p[1]);}),
  path_drawn:path?path.points.numberOfItems:0,
  waypoints:S.waypoints.map(function(wp){return [wp.n,screen(wp.x,wp.y)];}),
  obstacles:gObs.childNodes.length,fence:gF.childNodes.length,rally:gR.childNodes.length/2,
  scale_m:len,scale_px:screen(sx+len,0)[0]-screen(sx,0)[0],north_px:screen(0,1)[1]-screen(0,0)[1],
  hover_sample:toGeo(S.path.length?S.path[0][0]:0,S.path.length?S.path[0][1]:0)};
document.getElementById('render-report').textContent=JSON.stringify(rep);
document.documentElement.setAttribute('data-rendered','ok');
})();
"""


def _json_for_script(data: dict) -> str:
    """JSON that cannot end the ``<script>`` element it sits in."""
    return json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/").replace("<!--", "<\\!--")


def map_page(scenario, result, plan) -> str:
    """The page's HTML text (UTF-8). ``plan`` may be None (no safe path: the page says so, no waypoints)."""
    data = scene_data(scenario, result, plan)
    title = html.escape(f"{scenario.name}: {data['status']}")
    imports = "".join(f"<div>{html.escape(s)}</div>" for s in data["imports"])
    lengths = f"{result.final.length_m:.1f} m path, " if result.ok else ""
    n_wp = len(data["waypoints"])
    info = html.escape(f"{lengths}{n_wp} positioned mission items ({data['autopilot']}, numbered as "
                       f"QGroundControl shows them), clearance {scenario.world.clearance_m:g} m")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>{_STYLE}</style></head>
<body><header><b>{title}</b> &mdash; {info}{imports}</header>
<div id="wrap"><svg id="map" xmlns="http://www.w3.org/2000/svg" preserveAspectRatio="xMidYMid meet"
 role="img" aria-label="map of the plan"></svg>
<div id="legend"><div><span style="background:#9e9e9e"></span>building / obstacle</div>
<div><span style="background:#ef9a9a"></span>no-fly</div><div><span style="background:#1b5e20"></span>path</div>
<div><span style="background:#e65100"></span>waypoint (QGC number)</div>
<div><span style="background:#6a1b9a"></span>rally point</div>
<div><span style="border:2px dashed #1565c0;height:6px"></span>fence</div></div>
<div id="hover">move the pointer over the map</div></div>
<pre id="render-report" hidden></pre>
<script type="application/json" id="scene">{_json_for_script(data)}</script>
<script>{_SCRIPT}</script>
</body></html>
"""


__all__ = ["map_page", "scene_data"]
